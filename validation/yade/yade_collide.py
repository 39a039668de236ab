"""YADE: two 1 x 1 m blocks meet face to face at 1 m/s each, no damping, no gravity: momentum,
velocities exchanged, contact duration pi sqrt(m_eff / (kn t L))."""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(sys.argv[0])))  # yade -x: the script is argv[0]
from yadeblocks import main  # noqa: E402

main("collide")
