"""mjfault: a MuJoCo testbed for fault estimation and fault-tolerant control."""

__version__ = "0.1.0"
