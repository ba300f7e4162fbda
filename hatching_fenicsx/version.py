"""The package's version: one source, pyproject.toml, through the installed metadata."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("hatching-fenicsx")
except PackageNotFoundError:
    __version__ = "unknown (not installed)"
