"""The roverd on-disk layout: IQ1M's red-rover traces and what the simulator writes.

Modules: :mod:`~unrio.datasets.roverd.channels` (``meta.json``, ``raw``/``lzmaf`` channels,
``SensorWriter``), :mod:`~unrio.datasets.roverd.writer` (``TraceWriter``: a whole trace written into a
temporary sibling folder and renamed into place with a completeness marker),
:mod:`~unrio.datasets.roverd.radar_config` (radar config of a trace), :mod:`~unrio.datasets.roverd.trace`
(``RoverdTrace``), :mod:`~unrio.datasets.roverd.splits` (discovery, split YAMLs) and
:mod:`~unrio.datasets.roverd.lidar` (the Ouster LiDAR model and depth labels).
"""
