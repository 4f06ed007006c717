"""The C extension of the compiled loop, built with the drift guard's fingerprint.

Everything else about the package is in pyproject.toml. The extension is optional: without a C
compiler the install still succeeds and runs take the Python loop. It is built without fused
multiply-add or fast-math, so its floats are the Python loop's floats.

At build time ``twin/sim/compiled/fingerprint.py`` (standard library only, loaded by path: the
build environment has no numpy) hashes the closure of the Python code the C code mirrors (every
name it uses inside ``twin``, transitively) and the C source itself; the result goes into a
generated header, so the extension knows which sources it was built from
(``twin.sim.compiled._loop.FINGERPRINT``). The extension does not link MuJoCo: it calls the
bindings' public ``mujoco.mj_step`` (docs/architecture.md, "One fast loop").
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

ROOT = Path(__file__).resolve().parent
PACKAGE = ROOT / "twin"


def _fingerprint_module():
    spec = importlib.util.spec_from_file_location(
        "_twin_fingerprint", PACKAGE / "sim" / "compiled" / "fingerprint.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


class BuildWithFingerprint(build_ext):
    def build_extension(self, ext: Extension) -> None:
        fingerprint = _fingerprint_module()
        text = fingerprint.encode(fingerprint.compute(PACKAGE))
        header_dir = Path(self.build_temp) / "twin_fingerprint"
        header_dir.mkdir(parents=True, exist_ok=True)
        escaped = text.replace("\\", "\\\\").replace('"', '\\"')
        (header_dir / "twin_fingerprint.h").write_text(
            f'#define TWIN_FINGERPRINT "{escaped}"\n')
        ext.include_dirs.append(str(header_dir))
        super().build_extension(ext)


setup(
    ext_modules=[Extension(
        "twin.sim.compiled._loop",
        sources=["twin/sim/compiled/_loop.c"],
        extra_compile_args=["-O2", "-ffp-contract=off", "-fno-fast-math"],
        libraries=["m"],
        optional=True,
    )],
    cmdclass={"build_ext": BuildWithFingerprint},
)
