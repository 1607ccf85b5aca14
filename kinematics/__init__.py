"""Pure-numpy kinematics of a 6-leg Stewart platform (no GTSAM).

Units: mm and rad inside; mm and deg at JSON/CLI edges. Poses are
[x, y, z, roll, pitch, yaw] with ``R = Rz(yaw) Ry(pitch) Rx(roll)``.
"""

__version__ = "0.1.0"
