"""Physically based radar + IMU + LiDAR-label simulator writing IQ1M-layout (roverd) traces.

Public API (import from the submodules; this package import stays light):

* :mod:`unrio.sim.trajectory` — :class:`~unrio.sim.trajectory.Trajectory`, ``make_trajectory(kind, *, duration_s,
  seed, scene=None, planar=True, radar_yaw_rad=0.0, ..., vibration_mps=0.0)``, ``constant_velocity_trajectory``.
* :mod:`unrio.sim.imu` — ``ImuNoise``, ``IMU_PRESETS`` (``mti3``, ``gx5``, ``none``), ``simulate_imu``.
* :mod:`unrio.sim.world` — ``make_scene(kind, *, seed, layout=None, extent_m=None)``, ``Scene``, ``Primitives``,
  ``Scatterers``, ``Pedestrian``, ``MovingCar``, ``scene_from_primitives``, ``MATERIALS`` / ``MATERIAL_RF``
  (density and RCS; reflection, roughness, transmission).
* :mod:`unrio.sim.radar` — ``RadarSimConfig`` (calibrated nominal values), ``SimPhysics`` + ``draw_physics(rng)`` /
  ``nominal_physics()`` (one trace's physical parameters, ``PHYSICS_RANGES``), ``RadarSimulator`` (``frame(t, rng)``
  along a trajectory, ``frame_at_pose(t, p, R, v, rng)`` for a given pose), ``simulate_frame``, ``beat_signal``
  (exact per-chirp synthesis), ``radar_pose``.
* :mod:`unrio.sim.lidar` — ``label_images`` (depth + true radial-velocity images on the label grid).
* :mod:`unrio.sim.suites` — ``SuiteConfig``, ``load_suite``, ``list_suites``, ``simulate_trace``,
  ``generate_suite``, ``build_trace_world``, ``trace_physics``, ``scene_seed``.
* :mod:`unrio.sim.preview` — ``preview_png``, ``preview_trace``.
"""
