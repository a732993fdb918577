"""Watch a policy live: ``python analysis/play.py [policies/drs.pt ...] [--course flat]``.

Keys: space pause, right arrow one step, r new course, l LiDAR fan, p next policy, q quit.
Needs a display (else a one-line hint to use analysis/video.py). See taichi_quad/analysis/play.py.
"""
import sys

from taichi_quad.analysis.play import __doc__ as DOC, main

if __name__ == "__main__":
    sys.exit(main())
