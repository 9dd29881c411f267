"""sph-harness: verification and benchmark harness for weakly-compressible SPH."""

from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("sph-harness")
except PackageNotFoundError:  # pragma: no cover
    __version__ = "0+unknown"

from .api import compare, run, verify  # noqa: E402
from .errors import HarnessError  # noqa: E402

__all__ = ["run", "verify", "compare", "HarnessError", "__version__"]
