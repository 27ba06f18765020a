"""Benchmarks and their scene builders: measured figures for the docs, on the virtual rig.

May import every other package; only the CLI (``auscult bench``) imports it.
"""
