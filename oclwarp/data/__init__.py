"""Data shipped with oclwarp: the synthetic survey of the line3km preset (scripts/make_line3km.py)."""
