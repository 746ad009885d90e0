"""Options shared by the commands that open a user's trace (run, calibrate, doctor): one help text each."""

from __future__ import annotations

import typer

KIND = typer.Option(None, "--kind", help="Dataset kind (roverd | coloradar | rosbag | dca1000); guessed if not given.")
IMU = typer.Option(None, "--imu", help="DCA1000 capture: IMU CSV (t, ax, ay, az, gx, gy, gz) or ROS bag.")
BOARD = typer.Option(None, "--board", help="DCA1000 capture: board layout (awr1843boost, iwr6843aop, …; "
                     "see unrio.radar.boards).")
RADAR_CFG = typer.Option(None, "--radar-cfg", help="DCA1000 capture: SDK .cfg or Studio *_LogFile.txt.")
