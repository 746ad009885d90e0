"""Physical constants and sensor datasheet numbers shared by the simulator and the estimators (one place)."""

from __future__ import annotations

import math
from dataclasses import dataclass

GRAVITY_MPS2 = 9.81  #: gravity magnitude used by the IMU simulator and by every IMU model (world z-up, g along −z)

_DEG = math.pi / 180.0
_UG = 9.80665e-6  # 1 µg in m/s²


@dataclass(frozen=True)
class ImuNoiseDensities:
    """An IMU's error densities (continuous time, per √Hz) and typical turn-on bias residuals (1σ)."""

    acc_noise_density: float       #: m/s²/√Hz
    gyro_noise_density: float      #: rad/s/√Hz
    acc_bias_random_walk: float    #: m/s³/√Hz
    gyro_bias_random_walk: float   #: rad/s²/√Hz
    acc_bias_initial_sigma: float  #: m/s²
    gyro_bias_initial_sigma: float  #: rad/s


#: The one table of IMU noise presets; the simulator (:data:`unrio.sim.imu.IMU_PRESETS`) and the estimators
#: (:data:`unrio.odometry.imu.IMU_PARAMS`) both build theirs from it.
#:
#: * ``mti3`` (Xsens MTi 1-series datasheet): gyro noise 0.007 °/s/√Hz, accelerometer 120 µg/√Hz, gyro
#:   in-run bias stability 10 °/h; ``gx5`` (MicroStrain 3DM-GX5-25 datasheet): gyro 0.005 °/s/√Hz,
#:   accelerometer 100 µg/√Hz, bias instability 8 °/h. Bias random walks are the usual order-of-magnitude
#:   VIO tuning for such parts; initial biases are typical turn-on residuals.
#: * ``adis16448`` (the real ROS bag's IMU): the widely published Kalibr-style values for that part — gyro
#:   1.6968e-4 rad/s/√Hz, acc 2.0e-3 m/s²/√Hz, random walks 1.9393e-5 rad/s²/√Hz and 3.0e-3 m/s³/√Hz.
#: * ``rio-handheld``: EKF-RIO's noise for its real handheld data (acc 0.03 m/s²/√Hz, gyro 0.2 °/s/√Hz), an
#:   order of magnitude above datasheet densities, absorbing vibration, timing and scale errors. The
#:   datasheet ``adis16448`` values are overconfident on the real RIO bag (EKF-RIO diverges), so ROS-bag
#:   traces default to this.
IMU_NOISE: dict[str, ImuNoiseDensities] = {
    "mti3": ImuNoiseDensities(120 * _UG, 0.007 * _DEG, 4e-4, 3e-5, 0.05, 0.2 * _DEG),
    "gx5": ImuNoiseDensities(100 * _UG, 0.005 * _DEG, 2.5e-4, 2e-5, 0.02, 0.08 * _DEG),
    "adis16448": ImuNoiseDensities(2.0e-3, 1.6968e-4, 3.0e-3, 1.9393e-5, 0.1, 0.01),
    "rio-handheld": ImuNoiseDensities(0.03, 0.2 * _DEG, 1e-3, 1e-4 * _DEG, 0.02, 0.01),
}
