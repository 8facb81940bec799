"""quadsim: fault-tolerant formation flight of quadrotor teams (MuJoCo and the paper's model).

Importing the package imports nothing else, reads no file and sets nothing (no GL
backend, no environment variable).  See README.md for the map of the subpackages.
"""


def __getattr__(name: str):
    if name == "__version__":  # read from the installed metadata only when asked
        from importlib.metadata import PackageNotFoundError, version

        try:
            return version("quadsim")
        except PackageNotFoundError:  # a source tree that was never installed
            return "0+unknown"
    raise AttributeError(f"module 'quadsim' has no attribute {name!r}")
