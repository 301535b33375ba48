"""ASAM MDF 4 (``.MF4``, e.g. CSS Electronics CANedge "bus logging"): asammdf column access per
CAN channel group (CAN_DataFrame, CAN_ErrorFrame, CAN_RemoteFrame), in record chunks. CAN FD data
frames (``CAN_DataFrame.EDL`` = 1, up to 64 ``DataBytes``) are frames with ``is_fd`` True; without
an EDL channel, a frame of more than 8 bytes is FD. Times are
offsets from the header start time (converted to UTC: ``start_time_utc``); ``channel`` is
``BusChannel``; ``line_no`` the record index within its channel group."""
from __future__ import annotations

import datetime as _dt
import io
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import polars as pl

from mobility.can.formats.base import (
    NO,
    R_ERROR,
    R_REMOTE,
    R_TRUNCATED,
    SIGNATURE,
    Chunk,
    Head,
    ReadOptions,
    binary_from_matrix,
    empty_frames,
    empty_rejects,
    make_rejects,
)
from mobility.can.formats.gz import is_gzip
from mobility.compressed import open_input
from mobility.errors import InputError


def sniff(head: Head) -> int:
    """SIGNATURE for the MDF 4 file identification (``MDF     `` or unfinished ``UnFinMF ``, version 4.x)."""
    return SIGNATURE if head.raw[:8] in (b"MDF     ", b"UnFinMF ") and head.raw[8:10] == b"4." else NO


def read(path: Path, source: str, opts: ReadOptions) -> Iterator[Chunk]:
    return _iter_mf4(path, source, opts.chunk_records)


def _collect_quietly() -> None:
    import gc
    import sys

    hook = sys.unraisablehook
    sys.unraisablehook = lambda _u: None
    try:
        gc.collect()
    finally:
        sys.unraisablehook = hook


_KINDS = ("CAN_DataFrame", "CAN_ErrorFrame", "CAN_RemoteFrame")


def _iter_mf4(path: Path, source: str, chunk_records: int) -> Iterator[Chunk]:
    mdf = _open_mdf(path)
    try:
        st = mdf.header.start_time
        start = st.astimezone(_dt.UTC).replace(tzinfo=None) if st.tzinfo else st
        info = {"start_time_utc": start}
        said = False
        total = 0
        groups = list(_can_groups(mdf))
        if not groups and not any(g.channel_group.flags & _bus_event_flag() for g in mdf.groups):
            n_ch = sum(len(g.channels) for g in mdf.groups)
            raise InputError(path, f"an MF4 without CAN bus logging (no CAN_DataFrame channel group; "
                                   f"{len(mdf.groups)} groups of {n_ch} signal channels): a decoded or "
                                   "measurement MF4, not a raw CAN log")
        for gi, kind, n_records in groups:
            total += n_records
            got, why = 0, None
            for off in range(0, n_records, chunk_records):
                want = min(chunk_records, n_records - off)
                sig, why = _get_records(mdf, kind, gi, off, want)
                if sig is not None and len(sig.timestamps):
                    frames, rej = _records(sig, kind, gi, off, source)
                    got += len(sig.timestamps)
                    yield frames, rej, info
                if why is not None or sig is None or len(sig.timestamps) < want:
                    break
            if got < n_records:  # the channel group says how many records it has: count the rest
                msg = (f"group {gi}: {n_records - got} of its {n_records} records not in the file "
                       f"(cut short{': ' + why if why else ''})")
                said = True
                yield (empty_frames(), make_rejects(source, range(got, n_records), [msg] * (n_records - got),
                                                    R_TRUNCATED), {**info, "warning": f"{path.name}: {msg}"})
        cut = None if said else _unfinished_cut(path, mdf)
        if cut:
            yield (empty_frames(), make_rejects(source, [total], [cut], R_TRUNCATED),
                   {**info, "warning": f"{path.name}: {cut}"})
    finally:
        mdf.close()


def _unfinished_cut(path: Path, mdf) -> str | None:
    """Whether an *unfinalized* MDF (``UnFinMF``, as CANedge loggers write: the last data block's
    length and the record counts are not stored) ends inside a record: asammdf then drops the
    partial record silently. The raw records of each such data block are walked again by record id
    (asammdf's own ``sort_data_block``); bytes left over are a record cut short. Records after the
    cut cannot be counted (the file does not say how many there were). None when the file ends on a
    record boundary, is finalized, or is gzip-compressed."""
    try:
        with open(path, "rb") as f:
            if f.read(8) != b"UnFinMF ":
                return None
            from asammdf.blocks.mdf_v4 import sort_data_block
            from asammdf.blocks.utils import UINT8_uf, UINT16_uf, UINT32_uf, UINT64_uf

            unpack = {1: UINT8_uf, 2: UINT16_uf, 4: UINT32_uf, 8: UINT64_uf}
            size = path.stat().st_size
            seen = set()
            for g in mdf.groups:
                dg = g.data_group
                addr = dg.data_block_addr
                if not addr or addr in seen or dg.record_id_len not in unpack or not g.record_size:
                    continue
                seen.add(addr)
                f.seek(addr)
                hdr = f.read(24)
                if hdr[:4] != b"##DT" or int.from_bytes(hdr[8:16], "little") != 24:
                    continue  # a block whose length was written: asammdf checks it
                rem = sort_data_block(f.read(size - addr - 24), {i: [] for i in g.record_size},
                                      g.record_size, dg.record_id_len, unpack[dg.record_id_len])
                if rem:
                    return (f"the file ends inside a record ({len(rem)} bytes of it at the end): cut short; "
                            "the records after the cut are lost and cannot be counted (an unfinalized MDF "
                            "does not store its record count)")
    except Exception:  # noqa: BLE001 - a check that cannot be made says nothing
        return None
    return None


def _get_records(mdf, kind: str, gi: int, off: int, want: int):
    """(Signal of records ``off`` .. ``off + want``, None) - or, when asammdf cannot read them all
    (a truncated file: the last data block is cut), the longest readable prefix (bisection) and why
    the rest could not be read."""
    try:
        return mdf.get(kind, gi, record_offset=off, record_count=want, raw=False), None
    except Exception as e:  # asammdf raises many kinds for a cut block
        why = f"{type(e).__name__}: {str(e)[:200]}"
    lo, hi, best = 0, want - 1, None
    while lo <= hi:
        mid = (lo + hi) // 2
        if mid == 0:
            break
        try:
            best = mdf.get(kind, gi, record_offset=off, record_count=mid, raw=False)
            lo = mid + 1
        except Exception:  # noqa: BLE001
            hi = mid - 1
    return best, why


def _open_mdf(path: Path):
    """asammdf's ``MDF`` of ``path`` (gzip: decompressed in memory); ``InputError`` if unreadable."""
    try:
        from asammdf import MDF
    except ImportError as e:  # pragma: no cover
        raise InputError(path, "reading MF4 needs the asammdf package") from e
    err = None
    try:
        if is_gzip(path):  # decompressed in memory, with the bound of mobility.compressed
            with open_input(path) as f:
                src = io.BytesIO(f.read())
        else:
            src = str(path)
        return MDF(src)
    except InputError:
        raise
    except Exception as e:  # asammdf raises many kinds
        err = f"{type(e).__name__}: {e}"
    _collect_quietly()  # asammdf's half-built MDF4 complains in __del__; drop it now, silently
    raise InputError(path, f"cannot read MF4 file ({err[:300]})")


def _bus_event_flag() -> int:
    from asammdf.blocks.v4_constants import FLAG_CG_BUS_EVENT

    return FLAG_CG_BUS_EVENT


def _can_groups(mdf) -> Iterator[tuple[int, str, int]]:
    """(group index, frame kind, records) of the CAN bus-event channel groups that have records."""
    from asammdf.blocks.v4_constants import BUS_TYPE_CAN, FLAG_CG_BUS_EVENT

    for gi, group in enumerate(mdf.groups):
        cg = group.channel_group
        if not cg.flags & FLAG_CG_BUS_EVENT or cg.cycles_nr == 0:
            continue
        acq = cg.acq_source
        if acq is None or acq.bus_type != BUS_TYPE_CAN:
            continue
        names = [c.name for c in group.channels]
        kind = next((k for k in _KINDS if k in names), None)
        if kind is not None:
            yield gi, kind, cg.cycles_nr


def _records(sig, kind: str, gi: int, off: int, source: str) -> tuple[pl.DataFrame, pl.DataFrame]:
    """Frames and rejects of one chunk of records (``sig``: asammdf's Signal of the ``kind`` channel,
    records from ``off``): error/remote frame groups are all rejects; a data frame whose DataLength
    is beyond its DataBytes is a reject."""
    rec = sig.samples
    n = len(rec)
    fields = rec.dtype.names
    t = np.asarray(sig.timestamps, dtype=np.float64)
    idx = np.arange(off, off + n, dtype=np.int64)
    if kind != "CAN_DataFrame":
        ids = rec[f"{kind}.ID"].astype(np.int64) if f"{kind}.ID" in fields else np.zeros(n, np.int64)
        raw = [f"group {gi} record {i} t={ti:.6f} id=0x{int(x) & 0x1FFFFFFF:X}" for i, ti, x in zip(idx, t, ids)]
        return empty_frames(), make_rejects(source, idx, raw, R_ERROR if kind == "CAN_ErrorFrame" else R_REMOTE)
    ids = rec["CAN_DataFrame.ID"].astype(np.uint32)
    ide = rec["CAN_DataFrame.IDE"].astype(bool) if "CAN_DataFrame.IDE" in fields else (ids & 0x80000000) > 0
    dl = rec["CAN_DataFrame.DataLength"].astype(np.int64)
    mat = rec["CAN_DataFrame.DataBytes"]
    if mat.ndim == 1:
        mat = mat.reshape(n, -1)
    ch = rec["CAN_DataFrame.BusChannel"].astype(np.int64) if "CAN_DataFrame.BusChannel" in fields else None
    fd = rec["CAN_DataFrame.EDL"].astype(bool) if "CAN_DataFrame.EDL" in fields else np.zeros(n, bool)
    fd |= dl > 8
    frames = pl.DataFrame({
        "t_log_s": t,
        "channel": pl.Series(ch).cast(pl.String) if ch is not None else pl.Series([None] * n, dtype=pl.String),
        "frame_id": ids & 0x1FFFFFFF,
        "is_extended": ide,
        "is_fd": fd,
        "dlc": np.minimum(dl, 255).astype(np.uint8),
        "data": binary_from_matrix(mat, dl),
        "line_no": idx,
    })
    rej = empty_rejects()
    over = dl > mat.shape[1]
    if over.any():
        sel = np.flatnonzero(over)
        raw = [f"group {gi} record {idx[i]} t={t[i]:.6f} id=0x{int(ids[i]) & 0x1FFFFFFF:X} len={dl[i]}" for i in sel]
        rej = make_rejects(source, idx[sel], raw, f"DataLength beyond the {mat.shape[1]} stored DataBytes")
        frames = frames.filter(pl.Series(~over))
    return frames, rej
