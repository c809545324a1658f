"""The rows of a sweep on disk, written as batches finish.

``OUT/parts/part-NNNNNN.parquet``: one Parquet file per finished batch, each
written to a temporary name and renamed (a killed sweep never leaves half a
part); ``OUT/results.csv``: the same rows appended as they arrive;
``OUT/sweep.json``: the spec's definition, the run count and the timing. At the
end (and after an interruption) :meth:`ResultStore.finish` writes
``OUT/results.parquet`` and rewrites ``results.csv``: the planned runs in
order, one row each. ``resume`` reads the parts back and the sweep runs only
the run ids missing from them.
"""
from __future__ import annotations

import csv
import json
import os
from pathlib import Path

from .spec import METRIC_TYPES, PARAMETERS, SweepSpec, SweepSpecError


def flatten(d: dict, prefix: str = "") -> dict:
    """{"rmse": {"x": 1}} -> {"rmse.x": 1} (metrics.json, flattened)."""
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def columns(spec: SweepSpec) -> dict[str, str]:
    """Column name -> Arrow type name, in table order."""
    cols = {"index": "int64", "run_id": "string"}
    if spec.random:
        cols["sample"] = "int64"
    for d in spec.dimensions:
        choices = PARAMETERS[d.name].choices
        cols[d.name] = ("float64" if choices is None else
                        "bool" if isinstance(choices[0], bool) else "string")
    cols.update(status="string", error="string", lost="bool", stopped_early="bool")
    for m in spec.metrics:
        cols[m] = METRIC_TYPES.get(m, "float64")
    cols.update(run_time_s="float64", worker="string")
    return cols


def _schema(spec: SweepSpec):
    import pyarrow as pa
    types = {"bool": pa.bool_(), "string": pa.string(), "int64": pa.int64(), "float64": pa.float64()}
    return pa.schema([(n, types[t]) for n, t in columns(spec).items()])


class ResultStore:
    """Parquet parts and a CSV in ``out_dir`` for one spec."""

    def __init__(self, out_dir, spec: SweepSpec, *, resume: bool = False) -> None:
        from ..fmi.errors import require
        require("pyarrow", "sweep", "writing a sweep's results")
        self.out = Path(out_dir)
        self.parts = self.out / "parts"
        self.csv_path = self.out / "results.csv"
        self.spec = spec
        self.schema = _schema(spec)
        self.columns = list(columns(spec))
        meta = self.out / "sweep.json"
        existing = sorted(self.parts.glob("part-*.parquet")) if self.parts.is_dir() else []
        if existing and not resume:
            raise SweepSpecError(f"{self.out} holds results of a sweep already: pass --resume "
                                 f"to finish it, or another --out")
        if resume and meta.is_file():
            old = json.loads(meta.read_text()).get("definition")
            new = self._definition()
            if old is not None and old != new:
                diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
                raise SweepSpecError(f"--resume: the spec's {', '.join(diff)} changed since "
                                     f"{self.out} was written; use another --out")
        self.parts.mkdir(parents=True, exist_ok=True)
        self._next = len(existing)
        self._table = self._read_parts(existing)
        meta.write_text(json.dumps({"definition": self._definition()}, indent=2) + "\n")
        # the CSV restarts from what the parts hold (a killed writer may have cut a line)
        self._csv = open(self.csv_path, "w", newline="")
        self._writer = csv.DictWriter(self._csv, self.columns)
        self._writer.writeheader()
        if self._table is not None:
            self._writer.writerows(self._table.to_pylist())
        self._csv.flush()

    def _definition(self) -> dict:
        return {**self.spec.definition(), "metrics": list(self.spec.metrics),
                "columns": self.columns}

    def _read_parts(self, paths):
        import pyarrow as pa
        import pyarrow.parquet as pq
        if not paths:
            return None
        return pa.concat_tables([pq.read_table(p).select(self.columns).cast(self.schema)
                                 for p in paths])

    def done_ids(self) -> set[str]:
        return set() if self._table is None else set(self._table.column("run_id").to_pylist())

    def append(self, rows: list[dict]) -> None:
        """One finished batch: a Parquet part (atomic) and rows appended to the CSV."""
        import pyarrow as pa
        import pyarrow.parquet as pq
        table = pa.Table.from_pylist([{c: r.get(c) for c in self.columns} for r in rows],
                                     schema=self.schema)
        path = self.parts / f"part-{self._next:06d}.parquet"
        tmp = path.with_suffix(".tmp")
        pq.write_table(table, tmp)
        os.replace(tmp, path)
        self._next += 1
        self._table = table if self._table is None else pa.concat_tables([self._table, table])
        self._writer.writerows(table.to_pylist())
        self._csv.flush()

    def table(self, runs=None):
        """The rows so far (of the planned ``runs`` if given), one a run id, in order."""
        import pyarrow as pa
        import pyarrow.compute as pc
        t = self._table if self._table is not None else self.schema.empty_table()
        if runs is not None:
            t = t.filter(pc.is_in(t.column("run_id"), pa.array([r.run_id for r in runs])))
        # one row a run id (the last written), in run order
        ids = t.column("run_id").to_pylist()
        last = {rid: i for i, rid in enumerate(ids)}
        t = t.take(sorted(last.values()))
        return t.take(pc.sort_indices(t, [("index", "ascending")]))

    def finish(self, runs, timing: dict) -> None:
        """results.parquet and results.csv in run order; sweep.json with the timing."""
        import pyarrow.parquet as pq
        self._csv.close()
        t = self.table(runs)
        tmp = self.out / "results.parquet.tmp"
        pq.write_table(t, tmp)
        os.replace(tmp, self.out / "results.parquet")
        with open(self.csv_path, "w", newline="") as f:
            w = csv.DictWriter(f, self.columns)
            w.writeheader()
            w.writerows(t.to_pylist())
        meta = {"definition": self._definition(), "spec": self.spec.source,
                "planned": len(runs), "rows": t.num_rows, "timing": timing}
        (self.out / "sweep.json").write_text(json.dumps(meta, indent=2, default=str) + "\n")


def read_results(out_dir):
    """A finished sweep's table (pyarrow.Table) from OUT/results.parquet."""
    import pyarrow.parquet as pq
    return pq.read_table(Path(out_dir) / "results.parquet")
