"""The MJCF models, shipped inside the wheel as ``mjfault.models``."""

from importlib.resources import files
from pathlib import Path


def model_path(plant: str, filename: str | None = None) -> Path:
    """Path of ``models/<plant>/<filename>`` (default ``<plant>.xml``)."""
    path = Path(str(files(__name__).joinpath(plant, filename or f"{plant}.xml")))
    if not path.is_file():
        raise FileNotFoundError(f"no model file {path}")
    return path


def unnamed_elements(model) -> list[str]:
    """Elements of a compiled MjModel without a name (house style: everything is named and
    read by name), as "<type> <index>"; the world body is exempt. Empty for a clean model."""
    import mujoco

    counts = {
        mujoco.mjtObj.mjOBJ_BODY: model.nbody, mujoco.mjtObj.mjOBJ_JOINT: model.njnt,
        mujoco.mjtObj.mjOBJ_GEOM: model.ngeom, mujoco.mjtObj.mjOBJ_SITE: model.nsite,
        mujoco.mjtObj.mjOBJ_ACTUATOR: model.nu, mujoco.mjtObj.mjOBJ_SENSOR: model.nsensor,
        mujoco.mjtObj.mjOBJ_TENDON: model.ntendon, mujoco.mjtObj.mjOBJ_KEY: model.nkey,
        mujoco.mjtObj.mjOBJ_LIGHT: model.nlight, mujoco.mjtObj.mjOBJ_NUMERIC: model.nnumeric,
    }
    return [f"{objtype.name} {i}" for objtype, count in counts.items()
            for i in range(1 if objtype == mujoco.mjtObj.mjOBJ_BODY else 0, count)
            if not mujoco.mj_id2name(model, objtype, i)]
