"""Benchmarks that print ratios against a baseline measured in the same run.

``python -m bench`` runs every ``bench/<name>.py`` that defines ``main()``; ``python -m bench NAME``
runs one. Results are copied into ``docs/benchmarks.md`` by hand, with the command that made them.
"""
