"""adt: learn the sideslip of an articulated dump truck and use it in a gray-box MPC.

Units are SI everywhere inside the package (m, s, rad, m/s, kg, N); degrees appear only
at the edges (CLI output keys ending in ``_deg`` and plot axes).
"""

__version__ = "0.1.0"
