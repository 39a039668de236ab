"""YADE: a running-bond wall of loose 0.5 x 0.25 m bricks (three courses, --small: two) settling
under gravity with local damping 0.3: each course sinks by the compression of the joints below."""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(sys.argv[0])))  # yade -x: the script is argv[0]
from yadeblocks import main  # noqa: E402

main("wall")
