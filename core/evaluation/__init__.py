"""Evaluation: synthetic 2D from MoCap, error metrics, the seed's video and image protocols,
accuracy floors.

May import: every core sub-package but core.commands and core.cli.
"""
