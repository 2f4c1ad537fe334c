"""Stage `features`: the distance-transform features of every database entry.

For each tiny image, the squared distance transform of each of the 10 colour
channels (docs/method.md section 6: D(r) in R^(40 x 40 x 10)), stored quantized as
``colorglove.runtime.distance.quantize_dt`` codes (uint8, 16 KB per entry; at most 1/12
pixel of distance error, see ``colorglove.runtime.distance``).  The runtime re-ranks the
Hamming shortlist against these, and the boosting trains on them.  The
dataset is written contiguous and uncompressed so the runtime can
memory-map it instead of reading 1.6 GB at 100,000 entries.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from colorglove.pipeline import stages
from colorglove.runtime import artifacts as art
from colorglove.runtime.config import Config
from colorglove.runtime.distance import quantize_dt, squared_distance_transforms

CHUNK = 2000  # entries per transform batch (bounds the uint16 temporary at 64 MB)


def run(cfg: Config, artifacts: Path | str, *, overwrite: bool = False) -> Path:
    """Compute and write features.h5 from database.h5."""
    p = stages.plan(cfg, artifacts, "colorglove.features", inputs={"database": "colorglove.database"},
                    sections=("tiny",), overwrite=overwrite)
    if p.current:
        return p.out
    from colorglove.runtime.progress import progress

    with art.open_artifact(p.inputs["database"], "colorglove.database") as a:
        tiny = a["tiny"]
    n = len(tiny)
    with art.writing(p.out, "colorglove.features", config=cfg, inputs=p.inputs, depends=p.depends,
                     attrs={"encoding": "colorglove.runtime.distance.quantize_dt"}) as f:
        ds = f.create_dataset("dts", shape=(n, 10, 40, 40), dtype=np.uint8)  # contiguous: memory-mappable
        for start in progress(range(0, n, CHUNK), desc="features", unit="chunk", leave=False):
            ds[start : start + CHUNK] = quantize_dt(squared_distance_transforms(tiny[start : start + CHUNK]))
    return p.out
