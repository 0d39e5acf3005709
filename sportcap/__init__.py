"""sportcap: multi-LiDAR player tracking and Sparkle full-body motion capture.

The Python API (sportcap.api): `sportcap.process(log, out)` runs the pipeline as `sportcap process`
does; `sportcap.load_result(folder)` loads what it wrote. Both load on first use, so that
`import sportcap` (and the command line's start) stays light.
"""

__version__ = "0.1.0"
__all__ = ["process", "load_result", "Result"]


def __getattr__(name: str):
    if name in __all__:
        from sportcap import api

        return getattr(api, name)
    raise AttributeError(f"module 'sportcap' has no attribute {name!r}")
