"""Physical constants shared by the simulator and the estimators (one place)."""

GRAVITY_MPS2 = 9.81  #: gravity magnitude used by the IMU simulator and by every IMU model (world z-up, g along −z)
