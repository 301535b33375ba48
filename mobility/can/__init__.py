"""CAN ingestion: log readers, DBC/J1939/OBD-II decoding, mapping to the model's inputs.

Public API (others depend on exactly this):
    sniff_can(path) -> str | None
    read_frames(path) -> CanLog                (iter_frames(path) streams in chunks)
    load_dbcs(paths) -> list[cantools.database.Database]
    decode(frames, dbcs, *, obd2=True, j1939=True) -> DecodeResult
    model_inputs(signals, can_cfg, dbcs) -> pl.DataFrame
    gnss_time_pairs(signals) -> pl.DataFrame | None
    decode_logs(paths, dbcs, base_dir=None) -> DecodedLogs   (read + tag + sort + decode + undecoded
                                                              rejects of a set of logs: the mission
                                                              stage and ``mobility can``)
"""
from mobility.can.decoder import DecodeResult, decode, load_dbcs
from mobility.can.formats import FRAMES, CanLog, iter_frames, read_frames, sniff_can
from mobility.can.logs import DecodedLogs, decode_logs, undecoded_rejects
from mobility.can.mapping import MODEL_INPUTS, gnss_time_pairs, model_inputs

__all__ = [
    "FRAMES", "MODEL_INPUTS", "CanLog", "DecodeResult", "DecodedLogs", "decode", "decode_logs",
    "gnss_time_pairs", "iter_frames", "load_dbcs", "model_inputs", "read_frames", "sniff_can",
    "undecoded_rejects",
]
