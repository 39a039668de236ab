"""YADE: a 1 x 0.5 m block on a slope with friction 20 deg (gravity turned into the slope frame).
--variant slide: 30 deg, slides with a = g (sin 30 - cos 30 tan 20), no damping;
--variant stick: 15 deg, sticks (local damping 0.3 lets the normal spring settle)."""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(sys.argv[0])))  # yade -x: the script is argv[0]
from yadeblocks import main  # noqa: E402

main("slide")
