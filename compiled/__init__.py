"""Compiled (numba) kernels of the report's pipeline: ``perception``, ``decision`` and
``supporting_functions`` call them; see ``compiled/kernels.py``."""
