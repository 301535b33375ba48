"""Sentences to receiver epochs (see "Epoch rule" in the package docstring): numpy over the
sentence rows. Epochs are contiguous runs of rows, so per-epoch values are segmented reductions
(``reduceat``) at the epochs' first rows, and each value is taken by row index (``PRIORITY``)."""
from __future__ import annotations

import numpy as np
import polars as pl

PRIORITY = {
    "lat": ("GGA", "GNS", "RMC", "GLL"), "lon": ("GGA", "GNS", "RMC", "GLL"),
    "alt": ("GGA", "GNS"), "sep": ("GGA", "GNS"), "quality": ("GGA",), "nsat": ("GGA", "GNS"),
    "hdop": ("GGA", "GNS", "GSA"), "pdop": ("GSA",), "vdop": ("GSA",),
    "speed_kn": ("RMC", "VTG"), "course": ("RMC", "VTG"), "status": ("RMC",), "pos_mode": ("RMC", "GNS"),
}
"""For each epoch value, the sentence types it is taken from, first that has it wins."""

MASK_BITS = {"GGA": 1, "RMC": 2, "GNS": 4, "GLL": 8, "VTG": 16, "GSA": 32, "ZDA": 64}
"""Bit of each sentence type in an epoch's ``sentence_mask``."""


ONCE_PER_EPOCH = ("GGA", "RMC", "GNS", "GLL", "VTG", "ZDA")
"""Sentence types a receiver sends once per epoch (per talker): a second one with the same time of
day is a receiver whose clock did not advance, not more of the same epoch. (GSA is sent once per
constellation, several per epoch, and is not checked.)"""
R_REPEATED = "repeated {} within one epoch (time of day not advancing)"


def repeated_in_epoch(sent: pl.DataFrame) -> np.ndarray:
    """Rows (of sentences in line order, whole epochs) that repeat a type of ``ONCE_PER_EPOCH`` of
    the same talker within one epoch: only the first is used, the others go to rejects
    (``R_REPEATED``), so a frozen clock loses no line silently."""
    if sent.height < 2:
        return np.zeros(sent.height, bool)
    epoch = _epoch_bounds(sent, 0)[2]
    d = pl.DataFrame({"e": epoch, "t": sent["stype"], "k": sent["talker"].fill_null("")})
    # not the first (epoch, type, talker) in line order (a hash of the triple: 5x cheaper than a
    # window rank over the three keys)
    rep = d.select((~pl.struct("e", "t", "k").is_first_distinct()
                    & pl.col("t").is_in(ONCE_PER_EPOCH)).alias("r"))["r"]
    return rep.to_numpy()


def _last_valid(valid: np.ndarray, first: np.ndarray) -> np.ndarray:
    """Per epoch (rows ``first[k]`` to ``first[k+1]-1``): index of its last row where ``valid``, or -1."""
    idx = np.where(valid, np.arange(len(valid), dtype=np.int32), np.int32(-1))
    last = np.maximum.reduceat(idx, first).astype(np.int64)
    return np.where(last >= first, last, -1)


def form_epochs(sent: pl.DataFrame, carry_mode: int | None, epoch0: int):
    """Group sentences (sorted by line) into epochs numbered from ``epoch0``; ``carry_mode``: the mode
    state before them. Returns (epochs frame, mode state after the last sentence)."""
    n = sent.height
    tod_ff, ff_ok, epoch, first, last = _epoch_bounds(sent, epoch0)
    bits = sent["stype"].replace_strict(MASK_BITS, default=0, return_dtype=pl.Int16).to_numpy()
    ep_mask = np.bitwise_or.reduceat(bits, first).astype(np.int16)
    mode, mode_valid = _mode_state(sent, bits, ep_mask[epoch - epoch[0]], carry_mode)
    idx_cols = _value_rows(sent, bits, ep_mask, first)
    src_col = {"talker": "talker", "date_a": "date", "date_v": "date"}
    taken = sent.select([pl.col(src_col.get(c, c)).gather(pl.Series(np.where(i >= 0, i, 0)))
                         .alias(c) for c, i in idx_cols.items()])
    taken = taken.with_columns([pl.when(pl.Series(i >= 0)).then(pl.col(c)).alias(c)
                                for c, i in idx_cols.items()])
    mode_s = pl.Series("mode", np.where(mode_valid, mode, 0)[last], dtype=pl.Int8)
    line_no = sent["line_no"].to_numpy()
    out = pl.DataFrame({
        "epoch": epoch[first], "sentence_mask": ep_mask,
        "tod_us": pl.Series(tod_ff[last], dtype=pl.Int64), "line_no": line_no[first],
        "last_line": line_no[last], "mode": mode_s,
        "byte0": sent["b0"].to_numpy()[first], "byte1": sent["b1"].to_numpy()[last],
    })
    if not ff_ok[last].all():
        out = out.with_columns(tod_us=pl.when(pl.Series(ff_ok[last])).then(pl.col("tod_us")))
    if not mode_valid[last].all():
        out = out.with_columns(mode=pl.when(pl.Series(mode_valid[last])).then(pl.col("mode")))
    out = pl.concat([out, taken], how="horizontal")
    if n:
        last_mode = int(mode[-1]) if mode_valid[-1] else None
    else:
        last_mode = carry_mode
    return out, last_mode


def _epoch_bounds(sent: pl.DataFrame, epoch0: int):
    """(forward-filled time of day, whether it exists, epoch number of each row, each epoch's first
    and last row): a new epoch where the forward-filled time changes; a null time (leading) always
    does."""
    n = sent.height
    rown = np.arange(n)
    tod = sent["tod_us"]
    tod_valid = tod.is_not_null().to_numpy()
    tod_v = tod.fill_null(0).to_numpy()
    last_tod = np.maximum.accumulate(np.where(tod_valid, rown, -1))     # forward fill
    ff_ok = last_tod >= 0
    tod_ff = np.where(ff_ok, tod_v[np.maximum(last_tod, 0)], 0)
    change = np.ones(n, bool)
    change[1:] = ~(ff_ok[1:] & ff_ok[:-1] & (tod_ff[1:] == tod_ff[:-1]))
    epoch = np.cumsum(change, dtype=np.int64) + epoch0
    first = np.flatnonzero(change)
    last = np.concatenate((first[1:] - 1, [n - 1]))
    return tod_ff, ff_ok, epoch, first, last


def _mode_state(sent: pl.DataFrame, bits: np.ndarray, row_mask: np.ndarray, carry_mode: int | None):
    """gpsd-style mode state after each row: (mode, whether there is one). Sentences that set the mode
    (GGA, GNS, GSA, RMC/GLL status V) set it; RMC/GLL status A raise it to 2; GSA's fix type counts
    only in epochs with GGA/GNS (``row_mask``: the sentence mask of each row's epoch) and there only
    raises the mode (as gpsd)."""
    n = sent.height
    rown = np.arange(n)
    has_pos = (row_mask & 5) > 0
    is_gsa = (bits == 32)
    am = sent["abs_mode"]
    am_valid = am.is_not_null().to_numpy()
    am_v = am.fill_null(0).to_numpy().astype(np.int64)
    a_flag = sent["a_flag"].fill_null(False).to_numpy()
    gsa_raise = is_gsa & has_pos
    raise_valid = (gsa_raise & am_valid) | (~gsa_raise & a_flag)
    raise_v = np.where(gsa_raise, am_v, 2)
    is_abs = am_valid & ~gsa_raise
    last_abs = np.maximum.accumulate(np.where(is_abs, rown, -1))
    has_state = last_abs >= 0
    state = am_v[np.maximum(last_abs, 0)]
    if carry_mode is not None:
        state = np.where(has_state, state, carry_mode)
        has_state = np.ones(n, bool)
    raised = np.zeros(n, np.int64)                # 0 = none
    for level in (2, 3):
        cum = np.cumsum(raise_valid & (raise_v >= level))
        base = np.where(last_abs >= 0, cum[np.maximum(last_abs, 0)], 0)
        raised = np.where(cum > base, level, raised)
    mode = np.where(has_state, np.maximum(state, raised), raised)
    return mode, has_state | (raised > 0)


def _value_rows(sent: pl.DataFrame, bits: np.ndarray, ep_mask: np.ndarray,
                first: np.ndarray) -> dict[str, np.ndarray]:
    """For each epoch value (talker, the two date anchors, ``PRIORITY``'s columns): per epoch, the
    row it is taken from, or -1."""
    status = sent["status"]
    valid = {c: sent[c].is_not_null().to_numpy() for c in PRIORITY}
    is_a = (status == "A").fill_null(False).to_numpy()
    date_ok = sent["date"].is_not_null().to_numpy()
    is_rmc = bits == 2
    idx_cols = {
        "talker": _last_valid(((bits & (1 | 2 | 4 | 8 | 64)) > 0) & sent["talker"].is_not_null().to_numpy(),
                              first),
        "date_a": _last_valid(date_ok & ((bits == 64) | is_a), first),
        "date_v": _last_valid(date_ok & is_rmc & ~is_a & status.is_not_null().to_numpy(), first),
    }
    last_of: dict[str, np.ndarray] = {}           # last row of each type per epoch
    for c, types in PRIORITY.items():
        out = None
        for t in types:
            is_t = bits == MASK_BITS[t]
            if not (ep_mask & MASK_BITS[t]).any():
                continue                            # type absent from these sentences
            if (valid[c] | ~is_t).all():            # no nulls: the last row of the type
                if t not in last_of:
                    last_of[t] = _last_valid(is_t, first)
                li = last_of[t]
            else:
                li = _last_valid(valid[c] & is_t, first)
            out = li if out is None else np.where(out >= 0, out, li)
        idx_cols[c] = np.full(len(first), -1) if out is None else out
    return idx_cols
