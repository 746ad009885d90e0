"""experiments/ab/run.py: the unrio CLI with network.IMU_STILL_REST_CELL_SHARE from env STILL (unset or empty: the shipped
value; "off": None; else a float); with env CUELOG, every refined frame's (t, imu_still, refiner reason) is written there
as JSON at exit. With env UNDO=off the IMU track's reset is final again (ImuTrackSettings.undo_reset=False, the code
before H28); UNDO=nofuse: an undo does not fuse the answer that triggered it (undo_fuses_answer=False). TRACKSTART=on:
RefineSettings.unanchored_track_start=True in every refined read-out (H29). AMBIG=p: the iq1m-indoor velocity read-out's
RefineSettings.ambiguity_power = p (H30). ROTZ_DEG=a: every UNRIO velocity and PC answer turned by R_z(a) in the radar
frame, v → R v, Σ → R Σ Rᵀ (H34: an array yaw correction from `unrio calibrate`)."""
import atexit
import dataclasses
import json
import os
import sys

from unrio.velocity import imu_track, network, refine

if os.environ.get("UNDO") in ("off", "nofuse"):
    _init = imu_track.ImuTrack.__init__
    _set = {"undo_reset": False} if os.environ["UNDO"] == "off" else {"undo_fuses_answer": False}

    def init(self, T_body_radar=None, imu_preset="mti3", settings=None):
        _init(self, T_body_radar, imu_preset, dataclasses.replace(settings or imu_track.ImuTrackSettings(), **_set))

    imu_track.ImuTrack.__init__ = init

if os.environ.get("TRACKSTART") == "on":   # H29 candidate: an unanchored IMU track's prediction is one more start
    _rs = network.RefineSettings

    def settings(**k):
        return _rs(**{"unanchored_track_start": True, **k})

    network.RefineSettings = settings

if os.environ.get("AMBIG"):   # H30 candidate: the runner-up basin in the iq1m-indoor velocity read-out's σ (r^AMBIG)
    network.REFINE_SETTINGS["iq1m-indoor"][("velocity", "default")]["ambiguity_power"] = float(os.environ["AMBIG"])

if os.environ.get("KEPTCONFLICT") == "on":   # H35 candidate: the IMU-track conflict union on kept-prior answers too
    network.TRACK_CONFLICT_KEPT = True
if os.environ.get("ZSCALE"):   # H35z arm (the default since): "INDOOR,OUTDOOR" σ_z factors of the emitted Σ; 1,1 = off
    _zi, _zo = (float(x) for x in os.environ["ZSCALE"].split(","))
    network.EMITTED_SIGMA_AXIS_SCALE.update({"iq1m-indoor": {("velocity", "default"): (1.0, 1.0, _zi)},
                                             "iq1m-outdoor": {("velocity", "default"): (1.0, 1.0, _zo)}})
if os.environ.get("STILL"):
    network.IMU_STILL_REST_CELL_SHARE = None if os.environ["STILL"] == "off" else float(os.environ["STILL"])
if os.environ.get("CUELOG"):
    LOG: list = []
    _t = [None]
    _meas, _ref = network.NetworkVelocityEstimator.measurement, refine.SpectralRefiner.refine

    def measurement(self, t_s, *a, **k):
        _t[0] = float(t_s)
        return _meas(self, t_s, *a, **k)

    def ref(self, *a, **k):
        r = _ref(self, *a, **k)
        LOG.append([_t[0], bool(k.get("imu_still", False)), r.reason])
        return r

    network.NetworkVelocityEstimator.measurement = measurement
    refine.SpectralRefiner.refine = ref
    atexit.register(lambda: open(os.environ["CUELOG"], "w").write(json.dumps(LOG)))
if os.environ.get("ROTZ_DEG"):   # H34 diagnostic: every UNRIO / PC answer turned by R_z(ROTZ_DEG) in the radar frame
    import numpy as np

    from unrio.odometry.factors import yaw_rotation
    from unrio.velocity import pointcloud
    from unrio.velocity.measurement import VelocityMeasurement

    _Rz = yaw_rotation(np.radians(float(os.environ["ROTZ_DEG"])))

    def _turn(m):
        if isinstance(m, VelocityMeasurement):
            return dataclasses.replace(m, v_radar=_Rz @ np.asarray(m.v_radar, float),
                                       cov=_Rz @ np.asarray(m.cov, float) @ _Rz.T)
        return m

    for cls, name in ((network.NetworkVelocityEstimator, "measurement"), (pointcloud.PointCloudVelocityEstimator,
                                                                          "estimate")):
        def wrap(f):
            return lambda self, *a, **k: _turn(f(self, *a, **k))
        setattr(cls, name, wrap(getattr(cls, name)))
from unrio.cli.app import main  # noqa: E402

sys.exit(main())
