"""Where the rows of one estimate live on disk: part files, verification, the final merge.

Finished rays are written as atomic part files ``<out>.parts/<config hash>/part-<pid>-<token>-NNNNN.parquet``
(names unique per process).  Every stored file is read with its page checksums verified and every row
checked (:func:`doa.results.schema.read_verified`); a file that fails is moved aside into ``<out>.bad/`` (one
note names it) and its rays are searched again.  The final file is written only when the rows cover the
task list exactly: every (fault, controller, ray) once.  The caller holds the output's lock
(:mod:`doa.core.locking`), so nothing else writes here meanwhile.
"""

from __future__ import annotations

import os
import secrets
import time
from pathlib import Path
from typing import TYPE_CHECKING, Callable

from doa.core.errors import CorruptResults, JobError, ResultsError
from doa.core.outputs import probe_folder
from doa.estimator.config import ResolvedEstimate

if TYPE_CHECKING:
    import pandas as pd

# pandas and pyarrow (doa.results.schema) are imported where rows are read or written: a fresh estimate
# searches its first rays before it writes a part file, so it does not wait for them


class NoRows:
    """The stored rows when there are none (no file to read): no pandas needed."""

    fault = controller = ray = ()

    def __len__(self) -> int:
        return 0


def stored_keys(rows) -> set[tuple[str, str, int]]:
    """Return the (fault, controller, ray) keys of stored rows."""
    if not len(rows):
        return set()
    return set(zip(rows.fault, rows.controller, rows.ray.astype(int), strict=True))


def with_belief_columns(rows: pd.DataFrame, config) -> pd.DataFrame:
    """``rows`` with the ``believed`` and ``detection_delay`` columns (filled in for rows stored before them).

    Stored rows share the configuration hash, so they were computed with this configuration's belief.
    """
    import pandas as pd

    if not len(rows):
        return rows
    believed = rows.fault if config.believed is None else pd.Series(config.believed, index=rows.index)
    have = rows["believed"] if "believed" in rows else pd.Series(None, index=rows.index, dtype=object)
    delay = rows["detection_delay"] if "detection_delay" in rows else pd.Series(None, index=rows.index)
    return rows.assign(believed=have.fillna(believed),
                       detection_delay=delay.fillna(config.detection_delay).astype("int64"))


def check_output(out: Path, kind: str = "estimate", force: bool = False) -> str | None:
    """Fail before any computation when ``out`` cannot or must not be written.

    A path holding something other than a doa results file of ``kind`` is refused unless ``force``
    (a device or other non-regular file always).  Returns the stored configuration hash, if any.
    """
    if out.is_dir():
        raise JobError(f"output path {out} is a folder, expected a .parquet file path")
    stored = None
    if out.exists() or out.is_symlink():
        from doa.results.schema import file_kind, read_metadata

        if not out.is_file():
            raise JobError(f"output path {out} is not a regular file; refusing to replace it")
        try:
            meta = read_metadata(out)
            if file_kind(meta) != kind:
                raise ResultsError(f"{out}: a doa {file_kind(meta)} results file, not an {kind} one")
            stored = meta.get("config_hash")
        except CorruptResults:
            pass  # one of ours, damaged: moved aside when the stored rows are loaded
        except ResultsError as exc:
            if not force:
                why = str(exc).removeprefix(f"{out}: ")
                raise JobError(f"refusing to replace {out}: {why}; pass --force to replace it, or choose "
                               "another --out") from None
    probe_folder(out, "output path")  # the folder made and writable, or a one-line error (a JobError)
    return stored


class PartStore:
    """The part files and final file of one (output, configuration).

    ``schema`` and ``meta`` may be given as functions of no arguments, called when first needed (the first
    part file written or stored file read), so that the search can start before pandas and pyarrow load.
    """

    def __init__(self, est: ResolvedEstimate, out: Path, schema, meta: dict | Callable[[], dict],
                 note: Callable[[str], None]):
        self.est, self.out, self.note = est, out, note
        self._schema, self._meta = schema, meta
        self.parts = out.parent / f"{out.name}.parts" / est.config_hash
        self.prefix = f"part-{os.getpid()}-{secrets.token_hex(4)}-"
        self.seq = 0
        self.read: list[Path] = []  # part files whose rows the last load() returned

    @property
    def schema(self):
        """The rows' Arrow schema (built on first use)."""
        if callable(self._schema):
            self._schema = self._schema()
        return self._schema

    @property
    def meta(self) -> dict:
        """The files' key-value metadata (built on first use)."""
        if callable(self._meta):
            self._meta = self._meta()
        return self._meta

    def clean_temporaries(self) -> None:
        """Remove temporaries of killed runs (never renamed, never read)."""
        for stale in [*self.parts.glob(".*.tmp"), *self.out.parent.glob(f".{self.out.name}.*.tmp")]:
            stale.unlink(missing_ok=True)

    def write_part(self, rows: list[dict]) -> None:
        """Write finished rows as one new part file."""
        import pandas as pd

        from doa.results.schema import to_table, write_atomic

        self.parts.mkdir(parents=True, exist_ok=True)
        table = to_table(pd.DataFrame(rows), self.schema, {**self.meta, "part": "1"})
        write_atomic(table, self.parts / f"{self.prefix}{self.seq:05d}.parquet")
        self.seq += 1

    def _move_aside(self, path: Path, why: str) -> None:
        bad = self.out.parent / f"{self.out.name}.bad"
        bad.mkdir(parents=True, exist_ok=True)
        target = bad / f"{time.strftime('%Y%m%d-%H%M%S')}-{path.name}"
        os.replace(path, target)
        self.note(f"{path}: {why}; moved aside to {target}, its rays are searched again")

    def _verified(self, path: Path, is_part: bool) -> pd.DataFrame | None:
        import pandas as pd

        from doa.results.schema import read_verified

        try:
            df, attrs = read_verified(path, complete=False)
            if attrs.get("config_hash") != self.est.config_hash:
                raise ResultsError(f"{path}: written for configuration {attrs.get('config_hash')!r}, "
                                   f"expected {self.est.config_hash}")
            keys = zip(df.fault, df.controller, df.ray, strict=True)
            stray = ~pd.Series([self.est.is_task(f, c, int(r)) for f, c, r in keys], index=df.index,
                               dtype=bool)
            if (df.plant != self.est.plant.name).any() or stray.any():
                raise ResultsError(f"{path}: holds rows outside the task list of its configuration")
        except ResultsError as exc:
            self._move_aside(path, str(exc).removeprefix(f"{path}: "))
            return None
        if is_part:
            self.read.append(path)
        return df

    def load(self) -> pd.DataFrame | NoRows:
        """Return the verified stored rows of this configuration (final file if its hash matches, parts).

        :class:`NoRows` when there is no file to read.
        """
        frames, self.read = [], []
        if not self.out.is_file() and not self.parts.is_dir():
            return NoRows()
        import pandas as pd

        from doa.results.schema import KEY, read_metadata

        if self.out.is_file():
            try:
                same = read_metadata(self.out).get("config_hash") == self.est.config_hash
            except CorruptResults as exc:
                self._move_aside(self.out, str(exc).removeprefix(f"{self.out}: "))
                same = False
            except ResultsError:
                same = False  # a foreign file: check_output allowed replacing it
            if same:
                df = self._verified(self.out, is_part=False)
                frames += [df] if df is not None else []
        if self.parts.is_dir():
            for p in sorted(self.parts.glob("part-*.parquet")):
                df = self._verified(p, is_part=True)
                frames += [df] if df is not None else []
        frames = [f for f in frames if len(f)]
        if not frames:
            return pd.DataFrame(columns=self.schema.names)
        rows = pd.concat(frames, ignore_index=True).drop_duplicates(KEY, keep="first")
        return with_belief_columns(rows, self.est.config)

    def finish(self, rows: pd.DataFrame) -> None:
        """Write the final file (rows checked against the task list) and remove the part files."""
        from doa.results.schema import to_table, write_atomic

        est = self.est
        keys = stored_keys(rows)
        if len(rows) != est.n_tasks or len(keys) != est.n_tasks:
            raise ResultsError(f"{self.out}: refusing to write a short result: {len(keys)} of {est.n_tasks} "
                               "(fault, controller, ray) rows; rerun the same command to finish")
        order = {f: i for i, f in enumerate(est.faults)}, {c: i for i, c in enumerate(est.controllers)}
        rows = rows.assign(_f=rows.fault.map(order[0]), _c=rows.controller.map(order[1]))
        rows = rows.sort_values(["_f", "_c", "ray"]).drop(columns=["_f", "_c"]).reset_index(drop=True)
        write_atomic(to_table(rows, self.schema, self.meta), self.out)
        for p in self.read:
            p.unlink(missing_ok=True)
        if self.parts.is_dir() and not any(self.parts.iterdir()):
            self.parts.rmdir()
        if self.parts.parent.is_dir() and not any(self.parts.parent.iterdir()):
            self.parts.parent.rmdir()
