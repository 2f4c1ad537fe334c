"""Stage `rerank-store`: the re-rank's store of every database entry's glove pixels (rerank.h5).

The tracker re-ranks its Hamming shortlist by the exact tiny-image distance.  It used to read
the candidates' quantized distance transforms from ``features.h5`` (16 KB per entry, 1.6 GB
memory-mapped at 100,000 entries, most of it resident after a few hundred frames); it now
computes the very same distances from each entry's glove pixels as row runs
(``colorglove.runtime.rerank``: about 330 bytes per entry).  This stage writes those runs
from database.h5's tiny images: two compiled passes, about a second at 100,000 entries.
``features.h5`` stays what the code training (``train-codes``) reads.
"""

from __future__ import annotations

from pathlib import Path

from colorglove.pipeline import stages
from colorglove.runtime import artifacts as art
from colorglove.runtime.config import Config
from colorglove.runtime.rerank import SCHEMA, RerankStore


def run(cfg: Config, artifacts: Path | str, *, overwrite: bool = False) -> Path:
    """Compute and write rerank.h5 from database.h5; returns its path."""
    p = stages.plan(cfg, artifacts, SCHEMA, inputs={"database": "colorglove.database"}, overwrite=overwrite)
    if p.current:
        return p.out
    with art.open_artifact(p.inputs["database"], "colorglove.database") as a:
        tiny = a["tiny"]
    store = RerankStore.from_tiny(tiny, stored="quantized")
    attrs = {"stored": store.stored,
             "layout": "runs (y, x0, x1) tiny pixels per entry and colour; entry i colour c: "
                       "runs[offsets[10 * i + c - 1]:offsets[10 * i + c]]"}
    return art.write_artifact(p.out, SCHEMA, config=cfg, inputs=p.inputs, depends=p.depends,
                              datasets=store.to_datasets(), attrs=attrs)
