"""The seed paper's mathematics: control laws, design certificate, ideal reference model.

Pure functions and small frozen dataclasses over numpy; no MuJoCo, no I/O.
"""
