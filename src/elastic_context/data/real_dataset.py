"""The `data/real/dataset.h5` schema: processed real textiles, written atomically, read back.

Layout (units in attributes):
- `/` attrs: sigma_max [N/m], n_ec_max, n_steps, schema_version.
- `/textiles/<sample id>/` attrs: yarn, stitch, direction, width_m [m], excluded (JSON list).
- `/textiles/<sample id>/<trial>/` attrs: l0_m [m], n_outliers; datasets:
  curve_strain, curve_stress [N/m] (monotone loading envelope), step_strain (n_steps,),
  step_force (n_steps,) [N], ec_<n> (n,) [N/m] for n = 1..n_ec_max.
"""

from __future__ import annotations

import json
from pathlib import Path

import h5py

from elastic_context.data.real_records import Textile, Trial
from elastic_context.errors import DataError
from elastic_context.io import atomic_path

SCHEMA_VERSION = 1


def write_dataset(path: str | Path, textiles: list[Textile], sigma_max: float, n_ec_max: int, n_steps: int) -> None:
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as handle:
        handle.attrs.update(sigma_max=sigma_max, n_ec_max=n_ec_max, n_steps=n_steps, schema_version=SCHEMA_VERSION)
        handle.attrs["units"] = "strain [-], stress [N/m], force [N], length [m]"
        root = handle.create_group("textiles")
        for textile in textiles:
            group = root.create_group(textile.sample_id)
            group.attrs.update(yarn=textile.yarn, stitch=textile.stitch, direction=textile.direction,
                               width_m=textile.width_m,
                               excluded=json.dumps([list(item) for item in textile.excluded]))
            for trial in textile.trials:
                sub = group.create_group(trial.name)
                sub.attrs.update(l0_m=trial.l0_m, n_outliers=trial.n_outliers)
                for key in ("curve_strain", "curve_stress", "step_strain", "step_force"):
                    sub.create_dataset(key, data=getattr(trial, key))
                for n, vector in trial.ec.items():
                    sub.create_dataset(f"ec_{n}", data=vector)


def read_dataset(path: str | Path) -> tuple[list[Textile], dict]:
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: no such dataset (run the load_real stage first)")
    try:
        with h5py.File(path, "r") as handle:
            meta = {k: handle.attrs[k].item() if hasattr(handle.attrs[k], "item") else handle.attrs[k]
                    for k in ("sigma_max", "n_ec_max", "n_steps")}
            textiles = []
            for sample_id, group in handle["textiles"].items():
                trials = []
                for name, sub in group.items():
                    n_ec_max = int(meta["n_ec_max"])
                    trials.append(Trial(
                        name=name, l0_m=float(sub.attrs["l0_m"]), n_outliers=int(sub.attrs["n_outliers"]),
                        curve_strain=sub["curve_strain"][()], curve_stress=sub["curve_stress"][()],
                        ec={n: sub[f"ec_{n}"][()] for n in range(1, n_ec_max + 1)},
                        step_strain=sub["step_strain"][()], step_force=sub["step_force"][()],
                    ))
                trials.sort(key=lambda t: int(t.name.removeprefix("video")) if t.name.removeprefix("video").isdigit() else 0)
                textiles.append(Textile(
                    sample_id=sample_id, yarn=str(group.attrs["yarn"]), stitch=str(group.attrs["stitch"]),
                    direction=str(group.attrs["direction"]), width_m=float(group.attrs["width_m"]),
                    trials=tuple(trials), excluded=tuple(tuple(x) for x in json.loads(group.attrs["excluded"])),
                ))
    except (OSError, KeyError) as error:
        raise DataError(f"{path}: not a valid real dataset ({error})") from None
    return textiles, meta

