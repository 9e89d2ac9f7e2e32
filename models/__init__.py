"""The MJCF models, shipped inside the wheel as ``mjfault.models``."""

from importlib.resources import files
from pathlib import Path


def model_path(plant: str, filename: str | None = None) -> Path:
    """Path of ``models/<plant>/<filename>`` (default ``<plant>.xml``)."""
    path = Path(str(files(__name__).joinpath(plant, filename or f"{plant}.xml")))
    if not path.is_file():
        raise FileNotFoundError(f"no model file {path}")
    return path
