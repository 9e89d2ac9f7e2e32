"""The .rrd decoder: rerun's file reader in a worker process of its own (:class:`_Decoder`).

``python -m mjfault.record.decoder`` is the worker.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import sys
import tempfile
from pathlib import Path

import numpy as np
import rerun as rr

from mjfault.errors import ConfigError

from .layout import APPLICATION_ID, META_ENTITY, SCALARS_COLUMN, SIM_TIME, STEP, TEXT_COLUMN


def unreadable(path, exc: BaseException) -> str:
    """One line for a file that made a library raise: the type and the first line of it."""
    detail = (str(exc).splitlines() or [""])[0][:200]
    return f"{path}: not a readable mjfault file ({type(exc).__name__}{': ' + detail if detail else ''})"



def _iter_chunks(path: Path):
    try:
        reader = rr.chunk.RrdReader(path)
        recordings = reader.recordings()
    except RuntimeError as exc:  # rerun reports undecodable files as RuntimeError
        raise ConfigError(f"{path}: not a readable .rrd file ({exc})") from exc
    recs = [s for s in recordings if s.application_id == APPLICATION_ID]
    if len(recs) != 1:
        found = [s.application_id for s in recordings]
        raise ConfigError(
            f"{path}: expected one recording of application {APPLICATION_ID!r}; found {found}"
        )
    return reader, recs[0], reader.stream(store=recs[0])


def _column(rb, name: str):
    i = rb.schema.get_field_index(name)
    return None if i < 0 else rb.column(i)


def _one_per_row(col, what: str) -> np.ndarray:
    """Values of a list<...> column holding exactly one value a row."""
    offsets = col.offsets.to_numpy()
    if np.any(np.diff(offsets) != 1) or col.null_count:
        raise ConfigError(f"{what}: expected one value per row")
    return col.flatten().to_numpy(zero_copy_only=False)


def _decode(path: Path) -> dict:
    """Everything read_rrd takes from a recording, as plain values: what rerun decodes."""
    reader, store, stream = _iter_chunks(path)
    meta_text = None
    name = None
    parts: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    ranges: dict[str, list[float]] = {}
    entities: set[str] = set()
    for chunk in stream:
        ep = chunk.entity_path
        if ep.startswith("/__"):
            rb = chunk.to_record_batch()
            col = _column(rb, "RecordingInfo:name")
            if col is not None:
                name = col.flatten()[0].as_py()
            continue
        entities.add(ep)
        if chunk.is_static:
            if ep == META_ENTITY:
                col = _column(chunk.to_record_batch(), TEXT_COLUMN)
                if col is not None:
                    meta_text = col.flatten()[-1].as_py()
            continue
        rb = chunk.to_record_batch()
        col = _column(rb, SCALARS_COLUMN)
        steps = _column(rb, STEP)
        if col is None or steps is None:
            continue
        values = _one_per_row(col, f"{path}: {ep} {SCALARS_COLUMN}")
        k = steps.to_numpy(zero_copy_only=False).astype(np.int64)
        parts.setdefault(ep, []).append((k, values.astype(np.float64)))
        sim = _column(rb, SIM_TIME)
        for tl, arr in ((STEP, k.astype(float)),
                        (SIM_TIME, None if sim is None else
                         sim.cast("int64").to_numpy(zero_copy_only=False) * 1e-9)):
            if arr is not None and arr.size:
                lo_hi = ranges.setdefault(tl, [math.inf, -math.inf])
                lo_hi[0] = min(lo_hi[0], float(arr.min()))
                lo_hi[1] = max(lo_hi[1], float(arr.max()))
    return {"application_id": store.application_id, "recording_id": store.recording_id,
            "name": name, "has_blueprint": bool(reader.blueprints()), "meta_text": meta_text,
            "parts": parts, "ranges": ranges, "entities": sorted(entities)}


def _pack(decoded: dict, out: str) -> dict:
    """The worker's reply: a JSON header, the samples of every entity in an .npz."""
    series = sorted(decoded["parts"])
    arrays = {}
    for i, ep in enumerate(series):
        chunks = decoded["parts"][ep]
        arrays[f"k{i}"] = np.concatenate([k for k, _ in chunks])
        arrays[f"v{i}"] = np.concatenate([v for _, v in chunks])
    with open(out, "wb") as f:
        np.savez(f, **arrays)
    header = {k: v for k, v in decoded.items() if k != "parts"}
    return {"status": "ok", **header, "series": series}


def _unpack(reply: dict, out: str) -> dict:
    with np.load(out, allow_pickle=False) as z:
        parts = {ep: [(z[f"k{i}"], z[f"v{i}"])] for i, ep in enumerate(reply["series"])}
    return {**{k: v for k, v in reply.items() if k not in ("status", "series")}, "parts": parts}


def _serve() -> None:
    """``python -m mjfault.record.decoder``: decode the .rrd files named on stdin,
    one JSON request a line, one JSON reply a line (the protocol has stdout to itself)."""
    replies = os.fdopen(os.dup(1), "w")
    os.dup2(2, 1)  # whatever else prints goes to the log, not into the protocol
    for line in sys.stdin:
        request = json.loads(line)
        try:
            reply = _pack(_decode(Path(request["path"])), request["out"])
        except ConfigError as exc:
            reply = {"status": "error", "message": str(exc)}
        except BaseException as exc:  # noqa: BLE001 - reported by the parent as one line
            reply = {"status": "error", "message": unreadable(request["path"], exc)}
        replies.write(json.dumps(reply) + "\n")
        replies.flush()


class _Decoder:
    """The .rrd decoder of :func:`read_rrd`: rerun's reader in a worker process of its own.

    rerun 0.41 aborts the whole process on some damaged files (a Rust panic in arrow-ipc,
    "the offset of the new Buffer cannot exceed the existing length", built with
    panic = abort) instead of raising; in the worker, that costs the worker, which is
    reported as one line naming the file and started afresh for the next file. A plain
    subprocess (not multiprocessing): nothing of the caller's ``__main__`` is run again,
    nothing is forked from a process whose rerun threads could hold a lock, and no pickle
    crosses (JSON and an .npz). The worker ends when this process closes its stdin or dies.
    """

    def __init__(self):
        import atexit
        import threading

        self._proc = None
        self._lock = threading.Lock()
        atexit.register(self._stop)

    def _start(self) -> None:
        import subprocess

        import mjfault

        env = dict(os.environ)
        root = str(Path(mjfault.__file__).resolve().parents[1])
        env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
        self._log = tempfile.TemporaryFile()
        self._proc = subprocess.Popen([sys.executable, "-m", "mjfault.record.decoder"],
                                      stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._log,
                                      env=env)

    def _close(self, log: bool = True) -> None:
        """Let the worker go: its pipes (the worker's loop ends on EOF) and, unless the caller
        still reads it, its log. Left open, they reach the garbage collector, which warns."""
        for pipe in (self._proc.stdin, self._proc.stdout):
            with contextlib.suppress(OSError):  # (unflushed bytes to a dead worker)
                pipe.close()
        self._proc.wait(timeout=10)
        if log:
            self._log.close()
        self._proc = None

    def _stop(self) -> None:
        if self._proc is not None:
            self._close()

    def _died(self, path: Path) -> ConfigError:
        proc = self._proc
        self._close(log=False)
        code = proc.returncode
        self._log.seek(self._mark)
        log = self._log.read().decode("utf-8", "replace").splitlines()
        self._log.close()
        reason = next((log[i + 1].strip() for i, ln in enumerate(log[:-1]) if "panicked at" in ln), "")
        return ConfigError(f"{path}: rerun's reader died on this file (exit code {code}"
                           f"{': ' + reason[:160] if reason else ''}); a damaged recording")

    def decode(self, path: Path) -> dict:
        with self._lock:
            if self._proc is not None and self._proc.poll() is not None:
                self._close()  # it died between two reads
            if self._proc is None:
                self._start()
            self._log.seek(0, os.SEEK_END)
            self._mark = self._log.tell()
            fd, out = tempfile.mkstemp(prefix="mjfault-rrd-", suffix=".npz")
            os.close(fd)
            try:
                try:
                    self._proc.stdin.write((json.dumps({"path": str(path), "out": out}) + "\n").encode())
                    self._proc.stdin.flush()
                    line = self._proc.stdout.readline()
                except (BrokenPipeError, OSError):
                    line = b""
                if not line:
                    raise self._died(path)
                reply = json.loads(line)
                if reply["status"] != "ok":
                    raise ConfigError(reply["message"])
                return _unpack(reply, out)
            finally:
                os.unlink(out)


DECODER = _Decoder()



if __name__ == "__main__":
    _serve()
