"""python-can's readers as a fallback (PEAK TRC; ASC with decimal ids): its messages converted to
the frames table (CAN FD data frames too, ``is_fd`` as python-can gives it), remote and error
frames to rejects."""
from __future__ import annotations

import io
from collections.abc import Iterator
from pathlib import Path

import polars as pl

from mobility.can.formats.base import FRAMES, R_ERROR, R_REMOTE, Chunk, make_rejects
from mobility.can.formats.gz import open_log
from mobility.errors import InputError


def iter_python_can(path: Path, fmt: str, source: str) -> Iterator[Chunk]:
    """The whole file (``fmt`` "trc" or "asc") as one chunk. TRC: ``t_log_s`` are offsets from the
    ``$STARTTIME`` (info ``start_time_utc``, ``t0_epoch_s``)."""
    import can

    info: dict = {}
    try:
        fobj = io.TextIOWrapper(open_log(path), encoding="utf-8", errors="replace")
        if fmt == "trc":
            reader = can.TRCReader(fobj)
        elif fmt == "asc":
            reader = can.ASCReader(fobj)
        else:  # pragma: no cover
            raise ValueError(fmt)
        msgs = list(reader)
    except InputError:
        raise
    except Exception as e:
        raise InputError(path, f"cannot read {fmt.upper()} file ({type(e).__name__}: {e})") from e
    t0 = 0.0
    if fmt == "trc":
        t0 = float(getattr(reader, "_start_time", 0.0) or 0.0)
        st = reader.start_time
        info["start_time_utc"] = st.replace(tzinfo=None) if st else None
        info["t0_epoch_s"] = t0
    cols = {k: [] for k in FRAMES}
    rej_no, rej_raw, rej_reason = [], [], []
    for i, m in enumerate(msgs):
        if m.is_error_frame or m.is_remote_frame:
            rej_no.append(i)
            rej_raw.append(str(m))
            rej_reason.append(R_ERROR if m.is_error_frame else R_REMOTE)
            continue
        cols["t_log_s"].append(m.timestamp - t0)
        cols["channel"].append(None if m.channel is None else str(m.channel))
        cols["frame_id"].append(m.arbitration_id)
        cols["is_extended"].append(m.is_extended_id)
        cols["is_fd"].append(bool(m.is_fd))
        cols["dlc"].append(len(m.data))
        cols["data"].append(bytes(m.data))
        cols["line_no"].append(i)
    yield pl.DataFrame(cols, schema=FRAMES), make_rejects(source, rej_no, rej_raw, rej_reason), info
