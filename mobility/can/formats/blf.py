"""Vector BLF (binary logging format): a lean container/object walker (zlib containers, LOBJ
headers) that records object offsets only, then gathers all CAN_MESSAGE/CAN_MESSAGE2 fields with
numpy (python-can's struct layouts, after Toby Lorenz' vector_blf), and those of CAN_FD_MESSAGE (100)
and CAN_FD_MESSAGE_64 (101) objects: frames whose ``is_fd`` is the object's EDL flag (an FD object
may hold a classic frame), up to 64 data bytes (type 101: a data field shorter than its valid-bytes
count is padded with zeros, as python-can, CANoe and binlog.dll do). Times are offsets from the
header's system time (``start_time_utc``; ``t0_epoch_s`` as python-can adds it)."""
from __future__ import annotations

import datetime as _dt
import gzip
import struct
import zlib
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import polars as pl

from mobility.can.formats.base import (
    NO,
    R_ERROR,
    R_FD_LENGTH,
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
from mobility.can.formats.gz import open_log
from mobility.errors import InputError


def sniff(head: Head) -> int:
    """SIGNATURE for the ``LOGG`` file signature."""
    return SIGNATURE if head.raw.startswith(b"LOGG") else NO


def read(path: Path, source: str, opts: ReadOptions) -> Iterator[Chunk]:
    return _iter_blf(path, source)


_BLF_FILE_HDR = struct.Struct("<4sLBBBBBBBBQQLL8H8H")
_OBJ_BASE = struct.Struct("<4sHHLL")
_LOG_CONTAINER = struct.Struct("<H6xL4x")
_BLF_CAN, _BLF_CONTAINER, _BLF_ERR_EXT, _BLF_CAN2, _BLF_FD, _BLF_FD64 = 1, 10, 73, 86, 100, 101


def _systemtime(st) -> _dt.datetime | None:
    try:
        return _dt.datetime(st[0], st[1], st[3], st[4], st[5], st[6], st[7] * 1000)
    except ValueError:
        return None


def _iter_blf(path: Path, source: str) -> Iterator[Chunk]:
    """Walk the BLF containers. Per object only the header is looked at in Python (offset, type,
    header version); the CAN fields are then gathered with numpy for all objects of a container
    batch (32 MB) at once. Layouts as python-can's blf.py (after Toby Lorenz' vector_blf)."""
    f = open_log(path)
    try:
        info = _file_header(f, path)
        expected = info.pop("object_count")
        tail = b""
        obj_index = 0
        batch: list[bytes] = []
        batch_size = 0
        walk: dict = {}
        for payload in _payloads(f, walk):
            batch.append(payload)
            batch_size += len(payload)
            if batch_size >= 32 << 20:
                buf = tail + b"".join(batch)
                batch, batch_size = [], 0
                frames, rej, used = _blf_parse_buffer(buf, obj_index, source)
                obj_index += frames.height + rej.height
                tail = buf[used:]
                yield frames, rej, info
        buf = tail + b"".join(batch)
        frames, rej, used = _blf_parse_buffer(buf, obj_index, source)
        truncated = walk.get("truncated") or getattr(f, "truncated", None)
        if truncated or used < len(buf):
            msg = truncated or f"{len(buf) - used} bytes of an incomplete BLF object at end of file"
            read_n = obj_index + frames.height + rej.height
            # the header counts the file's objects: each one not read is a reject (one row if it does not)
            missing = list(range(read_n, expected)) if expected > read_n else [read_n]
            if expected > read_n:
                msg = f"{msg}: {expected - read_n} of the header's {expected} objects not read"
            rej = pl.concat([rej, make_rejects(source, missing, [msg] * len(missing), R_TRUNCATED)])
            info = {**info, "warning": msg}
        yield frames, rej, info
    except (EOFError, zlib.error, gzip.BadGzipFile) as e:
        raise InputError(path, f"truncated or corrupt gzip stream ({e})") from e
    finally:
        f.close()


def _file_header(f, path: Path) -> dict:
    """Read the file header (``f`` is left at the first object); info: start_time_utc, t0_epoch_s."""
    hdr = f.read(_BLF_FILE_HDR.size)
    if len(hdr) < _BLF_FILE_HDR.size or hdr[:4] != b"LOGG":
        raise InputError(path, "not a BLF file (no LOGG header) or truncated header")
    h = _BLF_FILE_HDR.unpack(hdr)
    start = _systemtime(h[14:22])
    start_epoch = start.replace(tzinfo=_dt.UTC).timestamp() if start else 0.0
    f.read(h[1] - _BLF_FILE_HDR.size)
    return {"start_time_utc": start, "t0_epoch_s": start_epoch, "object_count": int(h[12])}


def _payloads(f, walk: dict) -> Iterator[bytes]:
    """The (decompressed) payloads of the file's log containers, in order. Stops at the end of the
    file or at damage; then ``walk["truncated"]`` says what was wrong."""
    while True:
        base = f.read(_OBJ_BASE.size)
        if not base:
            return
        if len(base) < _OBJ_BASE.size:
            walk["truncated"] = f"truncated BLF object header ({len(base)} bytes at end of file)"
            return
        sig, _, _, obj_size, obj_type = _OBJ_BASE.unpack(base)
        if sig != b"LOBJ":
            walk["truncated"] = "corrupt BLF object (no LOBJ signature)"
            return
        body = f.read(obj_size - _OBJ_BASE.size)
        if len(body) < obj_size - _OBJ_BASE.size:
            walk["truncated"] = f"truncated BLF container ({len(body)} of {obj_size - _OBJ_BASE.size} bytes)"
            return
        f.read(obj_size % 4)
        if obj_type != _BLF_CONTAINER:
            continue
        method, _ = _LOG_CONTAINER.unpack_from(body)
        payload = body[_LOG_CONTAINER.size:]
        if method == 2:
            try:
                payload = zlib.decompress(payload)
            except zlib.error:
                walk["truncated"] = "corrupt zlib BLF container"
                return
        elif method != 0:
            continue
        yield payload


def _blf_parse_buffer(buf: bytes, first_index: int, source: str) -> tuple[pl.DataFrame, pl.DataFrame, int]:
    """Parse the objects in ``buf`` (concatenated container payloads). Returns frames, rejects and
    the number of bytes consumed (an object continuing past the end stays for the next batch)."""
    unpack = _OBJ_BASE.unpack_from
    find = buf.find
    n = len(buf)
    pos = 0
    offs: list[int] = []
    types: list[int] = []
    hvers: list[int] = []
    while pos + 16 <= n:
        p = find(b"LOBJ", pos, pos + 8)
        if p < 0:
            break
        if p + 16 > n:
            break
        _, hsize, hver, osize, otype = unpack(buf, p)
        if p + osize > n or osize < 16:
            break
        offs.append(p)
        types.append(otype)
        hvers.append(hver)
        pos = p + osize
    used = pos
    if not offs:
        return empty_frames(), empty_rejects(), used
    a = np.frombuffer(buf, dtype=np.uint8)
    offs_a = np.asarray(offs, dtype=np.int64)
    types_a = np.asarray(types, dtype=np.int64)
    hv_a = np.asarray(hvers, dtype=np.int64)
    # header after the 16-byte base: v1 = <LHHQ (16 bytes), v2 = <LBxHQ8x (24 bytes)
    body = offs_a + 16 + np.where(hv_a == 2, 24, 16)

    def u(pos_arr, width):
        idx = pos_arr[:, None] + np.arange(width)[None, :]
        b = a[idx].astype(np.uint64)
        return (b << (8 * np.arange(width, dtype=np.uint64))[None, :]).sum(axis=1)

    flags = u(offs_a + 16, 4)
    ts_raw = u(offs_a + 24, 8)  # v1 <LHHQ and v2 <LBxHQ8x: the timestamp is at +8 in both
    factor = np.where(flags == 1, 1e-5, 1e-9)
    t = ts_raw.astype(np.float64) * factor
    obj_no = first_index + np.arange(len(offs_a))
    can = np.isin(types_a, (_BLF_CAN, _BLF_CAN2))
    ci = np.flatnonzero(can)
    frames = empty_frames()
    rejects = []
    if ci.size:
        bp = body[ci]
        chan = u(bp, 2).astype(np.int64)
        fl = a[bp + 2]
        dlc = a[bp + 3].astype(np.int64)
        cid = u(bp + 4, 4).astype(np.uint32)
        mat = a[bp[:, None] + 8 + np.arange(8)[None, :]]
        remote = (fl & 0x80) > 0
        nb = np.minimum(dlc, 8)
        frames = pl.DataFrame({
            "t_log_s": t[ci],
            "channel": (chan - 1),
            "frame_id": cid & 0x1FFFFFFF,
            "is_extended": (cid & 0x80000000) > 0,
            "is_fd": np.zeros(ci.size, bool),
            "dlc": nb.astype(np.uint8),
            "data": binary_from_matrix(mat, nb),
            "line_no": obj_no[ci],
        }).with_columns(pl.col("channel").cast(pl.String))
        if remote.any():
            sel = np.flatnonzero(remote)
            rejects.append(make_rejects(source, obj_no[ci][sel], [f"BLF object {obj_no[ci][i]} id=0x{int(cid[i]) & 0x1FFFFFFF:X} remote" for i in sel], R_REMOTE))
            frames = frames.filter(pl.Series(~remote))
    sel = np.flatnonzero(types_a == _BLF_ERR_EXT)
    if sel.size:
        rejects.append(make_rejects(source, obj_no[sel], [f"BLF object {obj_no[i]} type {_BLF_ERR_EXT} t={t[i]:.6f}"
                                                          for i in sel], R_ERROR))
    fdi = np.flatnonzero((types_a == _BLF_FD) | (types_a == _BLF_FD64))
    if fdi.size:
        fd_frames, fd_rej = _fd_objects(a, u, offs_a[fdi], types_a[fdi], body[fdi], t[fdi], obj_no[fdi], source)
        frames = pl.concat([frames, fd_frames]).sort("line_no") if frames.height else fd_frames
        rejects.append(fd_rej)
    rej = pl.concat(rejects) if rejects else empty_rejects()
    return frames, rej, used


def _fd_objects(a: np.ndarray, u, offs: np.ndarray, types: np.ndarray, body: np.ndarray, t: np.ndarray,
                obj_no: np.ndarray, source: str) -> tuple[pl.DataFrame, pl.DataFrame]:
    """Frames and rejects of CAN_FD_MESSAGE (``<HBBLLBBB5x64s``: channel, flags, dlc, id, frame
    length, bit count, FD flags, valid bytes, data) and CAN_FD_MESSAGE_64 objects (``<BBBBLLLLLLLHBBL``:
    channel, dlc, valid bytes, tx count, id, frame length, flags, 4 bit-timing words, bit count,
    direction, ext data offset, crc; then the data), python-can's layouts and flags: EDL 0x1 /
    0x1000 (``is_fd``), remote 0x80 in the flags / 0x10 in the FD flags. ``u(pos, width)``: the
    little-endian unsigned integers at ``pos``."""
    n_buf = len(a)
    is64 = types == _BLF_FD64
    osize = u(offs + 8, 4).astype(np.int64)
    hsize = u(offs + 4, 2).astype(np.int64)
    short = body + np.where(is64, 40, 84) > offs + osize  # the object ends inside its own layout
    b = np.where(short, offs, body)  # (read from a safe place; those objects are rejects)
    chan = np.where(is64, a[b], u(b, 2)).astype(np.int64)
    cid = u(b + 4, 4).astype(np.uint32)
    flags64 = u(b + 12, 4)
    remote = np.where(is64, (flags64 & 0x10) > 0, (a[b + 2] & 0x80) > 0)
    is_fd = np.where(is64, (flags64 & 0x1000) > 0, (a[b + 13] & 0x1) > 0)
    valid = np.where(is64, a[b + 2], a[b + 14]).astype(np.int64)
    ext_off = a[b + 35].astype(np.int64)
    start = np.where(is64, b + 40, b + 20)
    present = np.where(is64, np.clip(np.minimum(valid, np.where(ext_off > 0, ext_off, osize) - hsize - 40), 0, 64),
                       np.minimum(valid, 64))
    cols = np.arange(64)
    mat = a[np.minimum(start[:, None] + cols[None, :], n_buf - 1)]
    mat = np.where(cols[None, :] < present[:, None], mat, 0).astype(np.uint8)
    nb = np.minimum(valid, 64)
    fid = cid & 0x1FFFFFFF
    reason = np.full(len(offs), "", dtype=object)
    reason[remote] = R_REMOTE
    reason[valid > 64] = R_FD_LENGTH
    reason[short] = "BLF object shorter than its CAN FD layout"
    ok = reason == ""
    frames = pl.DataFrame({
        "t_log_s": t[ok],
        "channel": (chan[ok] - 1),
        "frame_id": fid[ok],
        "is_extended": (cid[ok] & 0x80000000) > 0,
        "is_fd": is_fd[ok],
        "dlc": nb[ok].astype(np.uint8),
        "data": binary_from_matrix(mat[ok], nb[ok]),
        "line_no": obj_no[ok],
    }).with_columns(pl.col("channel").cast(pl.String))
    bad = np.flatnonzero(~ok)
    rej = make_rejects(source, obj_no[bad], [f"BLF object {obj_no[i]} type {types[i]} t={t[i]:.6f} id=0x{int(fid[i]):X} "
                                             f"valid bytes {valid[i]}" for i in bad], list(reason[bad]))
    return frames, rej
