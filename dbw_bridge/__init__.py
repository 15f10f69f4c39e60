"""dbw-bridge: a CAN-bus drive-by-wire bridge.

A pure core (:mod:`dbw_bridge.codec`, :mod:`dbw_bridge.e2e`,
:mod:`dbw_bridge.control`, :mod:`dbw_bridge.bridge`) fed by thin shells: the
real-time daemon, the log replay tool and the simulator.
"""

__version__ = "0.1.0"
