"""unrio: radar-inertial odometry from raw mmWave radar I/Q.

The public Python API lives in the sub-packages (``unrio.radar``, ``unrio.sim``, ``unrio.datasets``,
``unrio.model``, ``unrio.velocity``, ``unrio.odometry``, ``unrio.runner``, ``unrio.eval``); the ``unrio``
command is a thin shell over them. Every module logs to ``logging.getLogger(__name__)``, i.e. below the
``unrio`` logger, which carries a ``NullHandler``: applications decide where the messages go.
"""

import logging

__version__ = "0.1.0"

logging.getLogger(__name__).addHandler(logging.NullHandler())
