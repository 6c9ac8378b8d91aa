"""make3d-replication: a reproducible harness for two 2013 Make3D depth papers."""

__version__ = "0.1.0"
