"""Guidance: pure proportional navigation (Eq 36-37) and the vision approach to a safe distance.

Pure code: no sockets, clocks or globals; everything steps with an explicit ``dt``.
"""
