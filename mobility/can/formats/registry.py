"""The CAN log formats, in sniffing order. A new format is one module (``sniff(head)`` and
``read(path, source, options)``, see ``base.CanFormat``) plus one line here.

Recognition is by content: every sniffer answers SIGNATURE (magic bytes or a header line), BODY
(most first lines look like its frame lines) or NO; the first format with the strongest answer
wins, so any signature beats any body match, and among body matches the earlier line wins
(candump before ASC frame lines)."""
from mobility.can.formats import asc, blf, candump, csv, mf4, trc
from mobility.can.formats.base import CanFormat

REGISTRY: tuple[CanFormat, ...] = (
    CanFormat("blf", blf.sniff, blf.read, "Vector BLF"),
    CanFormat("mf4", mf4.sniff, mf4.read, "ASAM MF4"),
    CanFormat("csv", csv.sniff, csv.read, "python-can CSV"),
    CanFormat("trc", trc.sniff, trc.read, "PEAK TRC"),
    CanFormat("candump", candump.sniff, candump.read, "candump .log"),
    CanFormat("asc", asc.sniff, asc.read, "Vector ASC"),
)
