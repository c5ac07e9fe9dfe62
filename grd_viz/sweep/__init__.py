"""Sweeps of trials across envs, methods, seeds and config overrides: the grid (``spec``, no
Ray), running it on Ray (``engine``) and reading a finished or running sweep back (``results``)."""
