"""The machine's pip settings as ``uv pip install`` options, one field a line.

.ci/run installs with uv where it can (the same resolution as pip, in a fraction of the time)
and pip is configured by the machine (``pip config list``: its files and ``PIP_*`` variables),
which uv does not read. Translated: index-url, extra-index-url, find-links, constraint. pip
picks the best version over all its indexes: so does ``--index-strategy unsafe-best-match``.
With the argument ``cert``: pip's CA file alone (or nothing), for uv's ``SSL_CERT_FILE``.
Run with the virtualenv's Python (its pip).
"""

from __future__ import annotations

import ast
import subprocess
import sys

FLAGS = {"index-url": "--default-index", "extra-index-url": "--extra-index-url",
         "find-links": "--find-links", "constraint": "--constraints"}


def pip_settings() -> dict[str, list[str]]:
    """``pip config list`` lines ``scope.key='v1 v2'`` as key -> values (each once, in order)."""
    listed = subprocess.run([sys.executable, "-m", "pip", "config", "list"],
                            capture_output=True, text=True, check=True).stdout
    settings: dict[str, list[str]] = {}
    for line in listed.splitlines():
        name, _, quoted = line.partition("=")
        key = name.rpartition(".")[2]
        values = settings.setdefault(key, [])
        for value in ast.literal_eval(quoted).split():
            if value not in values:
                values.append(value)
    return settings


def main(argv: list[str]) -> None:
    settings = pip_settings()
    if argv == ["cert"]:
        sys.stdout.write("".join(settings.get("cert", [])[:1]))
        return
    fields = ["--index-strategy", "unsafe-best-match"]
    for key, flag in FLAGS.items():
        for value in settings.get(key, []):
            fields += [flag, value]
    sys.stdout.write("".join(f"{field}\n" for field in fields))


if __name__ == "__main__":
    main(sys.argv[1:])
