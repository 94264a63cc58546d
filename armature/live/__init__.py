"""Live capture (issue 15): a stream of skeleton frames drives a generated skeleton, causally.

>>> take = LiveTake(target_skeleton, "kinect-v2-csv", filter="none")
>>> take.push(t, positions, confidence)        # every frame, in order (cheap)
>>> pose = take.pose()                          # the newest frame on the target skeleton
>>> motion, report, retargeted, rt_report = take.finish()

Pure core: no web, queue or database imports. :mod:`.layouts` names each format's joints,
order, units and axes (the readers' conventions); :mod:`.filter` is the One Euro filter
run one frame at a time; :mod:`.lengths` estimates bone lengths as frames arrive;
:mod:`.poser` turns one frame into a pose of the target skeleton with the offline rig
and retarget functions; :mod:`.take` ties them together and, at the end, runs the
offline pipeline on the recorded frames for the saved BVH files.
"""

from .layouts import LiveInputError, StreamLayout, layout_for
from .take import LiveTake

__all__ = ["LiveInputError", "LiveTake", "StreamLayout", "layout_for"]
