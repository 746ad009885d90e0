"""Dataset readers behind one :class:`~unrio.datasets.trace.Trace` interface.

``open_trace(path)`` guesses the kind (roverd/IQ1M/simulated, ColoRadar, ROS bag); ``trace.check()`` (or
``trace.validate() -> list[Finding]``) reports what is wrong with it before a pass (see
:mod:`unrio.datasets.trace`); ``Synchronizer(trace)`` iterates radar frames with their IMU interval and
ground truth.
"""

from unrio.datasets.registry import guess_kind, open_trace
from unrio.datasets.sync import FrameBundle, Synchronizer
from unrio.datasets.trace import Finding, Trace, TraceMeta
from unrio.types import GroundTruth, ImuSamples, RadarPoints

__all__ = ["Finding", "FrameBundle", "GroundTruth", "ImuSamples", "RadarPoints", "Synchronizer", "Trace", "TraceMeta",
           "guess_kind", "open_trace"]
