"""sportcap: multi-LiDAR player tracking and Sparkle full-body motion capture."""

__version__ = "0.1.0"
