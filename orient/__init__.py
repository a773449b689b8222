"""The science and the run: vision, models, control, planning, the orchestrator and the CLI."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("oocyte-orient")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+src"
