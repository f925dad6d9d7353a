"""A compact CS184-style path tracer in Python + numba (Parts 1–5 of the homework)."""
