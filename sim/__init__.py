"""The PyBullet digital twin: the ``sim`` backend. Only this package imports pybullet."""
