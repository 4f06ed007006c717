"""The real lab: the lab runner, its robot client, QTM frames, interlocks and the lab log.

This is the code that runs against Qualisys Track Manager and the Khepera IV. It never loads the
simulator (``twin.sim``, MuJoCo) nor the stand-in that replaces the lab in a dry-run
(``twin.qtm``, ``twin.standin``): an import-linter contract says so.
"""
