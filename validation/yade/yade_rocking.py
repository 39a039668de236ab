"""YADE: a 0.2 x 1.0 m block released from rest on its corner, tilted by 0.9 (--variant return:
falls back onto its base at Housner's time) or 1.1 (--variant topple: falls onto its side) times
its critical angle atan(b/h); friction 40 deg holds the pivot."""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(sys.argv[0])))  # yade -x: the script is argv[0]
from yadeblocks import main  # noqa: E402

main("rocking")
