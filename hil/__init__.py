"""stewart-hil: the bridge between pose trajectories and six linear actuators.

Nothing here is imported eagerly: ``import hil`` stays cheap and never pulls in
python-can or pybullet.
"""

__version__ = "0.1.0"
