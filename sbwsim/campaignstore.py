"""The result store of a campaign: one Parquet partition per finished batch, written atomically.

Layout of ``DIR``::

    DIR/campaign.json                   the campaign: name, file, digest of its run ids, runs
    DIR/runs/part-<hash>.parquet        one finished batch; <hash> = 16 hex digits of the
                                        SHA-256 of its sorted run ids
    DIR/report/                         written by sbwsim.campaignreport

Each partition has one row per run: ``run_id``, ``seed``, ``period_s``, ``scenario``, ``cell``
(the axis values, canonical JSON), the scalar metrics of the first injected fault and of the run
(``detection_delay_s``, ``isolation_delay_s``, ``isolated``, ``rmse_rel``, ``false_alarms``,
``non_ok_episodes``, ``duration_s``; null where not defined) and ``metrics`` -- the run's record
(:func:`sbwsim.campaignrun.run_one`) as canonical JSON, byte for byte what the worker produced.

Atomic writes: a partition is written to ``.tmp-*`` in the same directory, flushed and fsynced,
renamed to its final name, and the directory fsynced.  A reader therefore sees a batch entirely or
not at all; a driver killed mid-write leaves a ``.tmp-*`` file, which :meth:`CampaignStore.open`
deletes.  Finished run ids are read back from the partitions, never kept elsewhere, so
``--resume`` after a ``kill -9`` runs exactly the runs that are in no partition: nothing finished
is lost and nothing is written twice.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from sbwbus.errors import ConfigError

MANIFEST = "campaign.json"
RUNS_DIR = "runs"
SCHEMA = pa.schema([
    ("run_id", pa.string()), ("seed", pa.int64()), ("period_s", pa.float64()), ("scenario", pa.string()),
    ("cell", pa.string()), ("detection_delay_s", pa.float64()), ("isolation_delay_s", pa.float64()),
    ("isolated", pa.bool_()), ("rmse_rel", pa.float64()), ("false_alarms", pa.int64()),
    ("non_ok_episodes", pa.int64()), ("duration_s", pa.float64()), ("metrics", pa.string()),
])


def _fsync_directory(directory: Path) -> None:
    descriptor = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(descriptor)
    finally:
        os.close(descriptor)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically: temporary file, fsync, rename, fsync of the directory."""
    descriptor, temporary = tempfile.mkstemp(prefix=".tmp-", dir=path.parent)
    try:
        with os.fdopen(descriptor, "wb") as stream:
            stream.write(data)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(temporary, path)
    finally:
        Path(temporary).unlink(missing_ok=True)      # only left when the write or the rename failed
    _fsync_directory(path.parent)


def partition_name(run_ids: list[str]) -> str:
    """``part-<16 hex digits of the SHA-256 of the sorted ids>.parquet``."""
    digest = hashlib.sha256("\n".join(sorted(run_ids)).encode()).hexdigest()[:16]
    return f"part-{digest}.parquet"


def row_of(run_id: str, cell: dict, metrics_json: str) -> dict:
    """One partition row of a run: its id, cell, scalar metrics and the record JSON."""
    record = json.loads(metrics_json)
    metrics = record["metrics"]
    fault = metrics["faults"][0] if metrics["faults"] else {}
    axes = {key: value for key, value in cell.items() if key not in ("seed", "period_s")}
    return {"run_id": run_id, "seed": record["seed"], "period_s": record["period_s"], "scenario": record["scenario"],
            "cell": json.dumps(axes, sort_keys=True, separators=(",", ":")),
            "detection_delay_s": fault.get("detection_delay_s"), "isolation_delay_s": fault.get("isolation_delay_s"),
            "isolated": fault.get("isolated"), "rmse_rel": fault.get("rmse_rel"),
            "false_alarms": metrics["false_alarms"], "non_ok_episodes": len(metrics["non_ok_episodes"]),
            "duration_s": metrics["duration_s"], "metrics": metrics_json}


class CampaignStore:
    """The store in ``directory`` (see the module docstring); create it with :meth:`open`."""

    def __init__(self, directory: Path) -> None:
        self.directory = Path(directory)
        self.runs = self.directory / RUNS_DIR

    @classmethod
    def open(cls, directory: Path, manifest: dict, resume: bool) -> "CampaignStore":
        """Open (or create) the store for the campaign described by ``manifest``.

        Parameters
        ----------
        directory : Path
            The ``--out`` directory.
        manifest : dict
            Must hold ``digest``: a store of another campaign is refused.
        resume : bool
            Without it, a store that already holds results is refused.

        Raises
        ------
        ConfigError
            The directory cannot be created, holds another campaign, or holds results and
            ``resume`` is false.
        """
        store = cls(directory)
        flag = "<flag --out>"
        try:
            store.runs.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise ConfigError(f"--out = {str(directory)!r}: cannot create directory: {error.strerror}", flag) from None
        manifest_path = store.directory / MANIFEST
        if manifest_path.is_file():
            old = json.loads(manifest_path.read_text(encoding="utf-8"))
            if old.get("digest") != manifest["digest"]:
                raise ConfigError(f"--out = {str(directory)!r} holds campaign {old.get('name')!r} with other runs "
                                  f"(digest {str(old.get('digest'))[:12]}, this one {manifest['digest'][:12]}): "
                                  f"choose another --out", flag)
        for stale in store.runs.glob(".tmp-*"):
            stale.unlink()
        if store.partitions() and not resume:
            raise ConfigError(f"--out = {str(directory)!r} already holds {len(store.partitions())} finished "
                              f"batches of this campaign: pass --resume to continue, or choose another --out", flag)
        atomic_write_bytes(manifest_path, (json.dumps(manifest, indent=2, sort_keys=True) + "\n").encode())
        return store

    def partitions(self) -> list[Path]:
        """The finished partitions, sorted by name."""
        return sorted(self.runs.glob("part-*.parquet"))

    def finished_ids(self) -> set[str]:
        """The run ids of every finished partition."""
        ids: set[str] = set()
        for path in self.partitions():
            ids.update(pq.read_table(path, columns=["run_id"]).column("run_id").to_pylist())
        return ids

    def write_batch(self, rows: list[dict]) -> Path:
        """Write one finished batch (rows of :func:`row_of`) as a partition, atomically.

        A partition of the same run ids already present is left alone (never written twice).
        """
        path = self.runs / partition_name([row["run_id"] for row in rows])
        if path.exists():
            return path
        table = pa.Table.from_pylist(rows, schema=SCHEMA)
        sink = pa.BufferOutputStream()
        pq.write_table(table, sink, compression="zstd")
        atomic_write_bytes(path, sink.getvalue().to_pybytes())
        return path

    def iter_metrics(self, rows: int = 4096) -> Iterator[tuple[str, str]]:
        """Every stored run as ``(run id, record JSON as written)``, streamed.

        The partitions are read one at a time, ``rows`` rows at a time, and only their
        ``run_id`` and ``metrics`` columns: memory stays bounded by a partition's record batch,
        whatever the number of runs in the store.
        """
        for path in self.partitions():
            for batch in pq.ParquetFile(path).iter_batches(batch_size=rows, columns=["run_id", "metrics"]):
                yield from zip(batch.column("run_id").to_pylist(), batch.column("metrics").to_pylist())

    def records(self) -> dict[str, tuple[dict, str]]:
        """Every stored run: run id -> (cell, record JSON as written)."""
        out = {}
        for path in self.partitions():
            table = pq.read_table(path, columns=["run_id", "cell", "period_s", "seed", "metrics"]).to_pylist()
            for row in table:
                cell = dict(json.loads(row["cell"]), period_s=row["period_s"], seed=row["seed"])
                out[row["run_id"]] = (cell, row["metrics"])
        return out
