"""unrio: radar-inertial odometry from raw mmWave radar I/Q.

The public Python API lives in the sub-packages (``unrio.radar``, ``unrio.sim``, ``unrio.datasets``,
``unrio.model``, ``unrio.velocity``, ``unrio.odometry``, ``unrio.eval``); the ``unrio`` command is a thin
shell over them.
"""

__version__ = "0.1.0"
