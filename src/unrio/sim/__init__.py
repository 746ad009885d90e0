"""Physically based radar + IMU + LiDAR-label simulator writing IQ1M-layout (roverd) traces.

Public API (import from the submodules; this package import stays light):

* :mod:`unrio.sim.trajectory` — :class:`~unrio.sim.trajectory.Trajectory`, ``make_trajectory(kind, *, duration_s,
  seed, scene=None, planar=True, radar_yaw_rad=0.0, ...)``, ``constant_velocity_trajectory``.
* :mod:`unrio.sim.imu` — ``ImuNoise``, ``IMU_PRESETS`` (``mti3``, ``gx5``, ``none``), ``simulate_imu``.
* :mod:`unrio.sim.world` — ``make_scene(kind, *, seed, layout=None, extent_m=None)``, ``Scene``, ``Primitives``,
  ``Scatterers``, ``Pedestrian``, ``MovingCar``, ``scene_from_primitives``.
* :mod:`unrio.sim.radar` — ``RadarSimConfig``, ``RadarSimulator``, ``beat_signal``, ``radar_pose``.
* :mod:`unrio.sim.lidar` — ``label_images`` (depth + true radial-velocity images on the label grid).
* :mod:`unrio.sim.suites` — ``SuiteConfig``, ``load_suite``, ``list_suites``, ``simulate_trace``,
  ``generate_suite``, ``build_trace_world``, ``scene_seed``.
* :mod:`unrio.sim.preview` — ``preview_png``, ``preview_trace``.
"""
