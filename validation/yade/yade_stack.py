"""YADE: five (--small: three) 1 x 0.5 m blocks stacked on the ground, settling with local damping
0.3: the normal force of each joint equals the weight above it."""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(sys.argv[0])))  # yade -x: the script is argv[0]
from yadeblocks import main  # noqa: E402

main("stack")
