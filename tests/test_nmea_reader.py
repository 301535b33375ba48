"""read_nmea on small hand-made logs: checksums, rejects, dates over midnight, chunking, errors;
sniff_nmea on NMEA and non-NMEA files."""
from __future__ import annotations

import datetime as dt
import gzip
from functools import reduce

import polars as pl
import pytest
from polars.testing import assert_frame_equal

from mobility.errors import InputError
from mobility.nmea import read_nmea, sniff_nmea
from mobility.schemas import GPS_FIXES, REJECTS


def ck(body: str, lower: bool = False) -> str:
    x = reduce(lambda a, b: a ^ b, body.encode(), 0)
    return f"${body}*{x:02x}" if lower else f"${body}*{x:02X}"


def gga(t: str, q: int = 1, talker: str = "GP") -> str:
    return ck(f"{talker}GGA,{t},4807.038,N,01131.000,E,{q},08,0.9,545.4,M,46.9,M,,")


def rmc(t: str, d: str = "230394", talker: str = "GP") -> str:
    return ck(f"{talker}RMC,{t},A,4807.038,N,01131.000,E,022.4,084.4,{d},003.1,W")


def write(tmp_path, lines, name="log.nmea"):
    p = tmp_path / name
    p.write_bytes(("\r\n".join(lines) + "\r\n").encode("latin-1") if isinstance(lines, list) else lines)
    return p


def test_values_and_schema(tmp_path):
    p = write(tmp_path, [gga("123519"), rmc("123519"), ck("GPVTG,084.4,T,077.8,M,022.4,N,041.5,K,A"),
                         ck("GPGSA,A,3,04,05,,09,12,,,24,,,,,2.5,1.3,2.1")])
    res = read_nmea(p)
    assert list(res.fixes.columns[:len(GPS_FIXES)]) == list(GPS_FIXES)
    assert res.rejects.schema == pl.Schema(REJECTS)
    r = res.fixes.row(0, named=True)
    assert r["utc"] == dt.datetime(1994, 3, 23, 12, 35, 19) + dt.timedelta(weeks=1024) or \
        r["utc"] == dt.datetime(1994, 3, 23, 12, 35, 19)
    assert r["lat_deg"] == pytest.approx(48 + 7.038 / 60, abs=1e-12)
    assert r["lon_deg"] == pytest.approx(11 + 31.0 / 60, abs=1e-12)
    assert r["alt_hae_m"] == pytest.approx(545.4 + 46.9)
    assert r["speed_mps"] == pytest.approx(22.4 * 1852 / 3600)
    assert (r["pdop"], r["hdop"], r["vdop"]) == (2.5, 0.9, 2.1)
    assert (r["mode"], r["fix_quality"], r["num_sats"], r["talker"]) == (3, 1, 8, "GP")
    assert res.stats["lines"] == 4 and res.stats["epochs"] == 1 and res.rejects.height == 0


def test_rollover_rule_on_1994_date(tmp_path):
    # 1994-03-23 is before 2000-01-01: taken as a rollover date, +1024 weeks = 2013-11-06
    res = read_nmea(write(tmp_path, [gga("123519"), rmc("123519")]))
    assert res.fixes["utc"][0] == dt.datetime(2013, 11, 6, 12, 35, 19)
    assert any("rollover" in w for w in res.stats["warnings"])


def test_bad_lines_rejected_with_reasons(tmp_path):
    good = rmc("120000", "161211")
    bad_ck = good[:-2] + ("00" if good[-2:] != "00" else "11")
    lines = ["# header", "", good, gga("120001"), bad_ck, "$GPGGA,120002,4807.038,N", "$GPGGA,1200$GPRMC,1",
             "\x00\x00\x00", "\xff\xfe garbage", "no sentence here", ck("GPGSV,1,1,00"),
             "$GPGGA,120003,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,", ck("GPGGA,,,,,,0,00,,,M,,M,,")]
    res = read_nmea(write(tmp_path, lines))
    reasons = dict(zip(res.rejects["line_no"].to_list(), res.rejects["reason"].to_list()))
    assert reasons == {1: "header/comment line", 2: "empty line", 5: "bad checksum",
                       6: "no checksum", 7: "run-together sentences", 8: "NUL bytes",
                       9: "binary garbage (non-ASCII/control bytes)", 10: "not an NMEA sentence",
                       11: "ignored sentence GSV", 12: "no checksum", 13: "no valid time of day in GGA"}
    assert res.stats["lines"] == len(lines) == res.stats["lines_used"] + res.rejects.height
    assert res.fixes.height == 2


def test_no_checksum_option(tmp_path):
    lines = ["$GPGGA,120003,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,",
             "$GPRMC,120003,A,4807.038,N,01131.000,E,022.4,084.4,161211,003.1,W"]
    with pytest.raises(InputError, match="no checksum"):
        read_nmea(write(tmp_path, lines))
    assert read_nmea(write(tmp_path, lines), allow_no_checksum=True).fixes.height == 1


def test_lower_case_checksum(tmp_path):
    res = read_nmea(write(tmp_path, [ck(gga("120000")[1:-3], lower=True), rmc("120000", "161211")]))
    assert res.fixes.height == 1 and res.rejects.height == 0


def test_midnight_date_carried_to_gga_only_epochs(tmp_path):
    lines = [rmc("235958.5", "161211"), gga("235959.5"), gga("000000.5"), gga("000001.5")]
    res = read_nmea(write(tmp_path, lines))
    assert res.fixes["utc"].to_list() == [dt.datetime(2011, 12, 16, 23, 59, 58, 500000),
                                          dt.datetime(2011, 12, 16, 23, 59, 59, 500000),
                                          dt.datetime(2011, 12, 17, 0, 0, 0, 500000),
                                          dt.datetime(2011, 12, 17, 0, 0, 1, 500000)]


def test_date_from_argument_and_missing_date_error(tmp_path):
    p = write(tmp_path, [gga("235959"), gga("000000")])
    with pytest.raises(InputError, match="no date") as e:
        read_nmea(p)
    assert str(p) in str(e.value)
    res = read_nmea(p, date=dt.date(2011, 12, 16))
    assert res.fixes["utc"].to_list() == [dt.datetime(2011, 12, 16, 23, 59, 59),
                                          dt.datetime(2011, 12, 17, 0, 0, 0)]


@pytest.mark.parametrize("content", [b"", b"# only a header\n", b"\x00\x01\x02" * 100, b"foo,bar\n"])
def test_file_without_epoch_is_one_clear_error(tmp_path, content):
    p = write(tmp_path, content)
    with pytest.raises(InputError, match="no usable NMEA epoch") as e:
        read_nmea(p)
    assert e.value.path == str(p)


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_nmea(tmp_path / "nope.nmea")


@pytest.mark.slow
def test_chunking_gives_same_result(tmp_path):
    lines = []
    for i in range(200):
        t = f"2359{i % 60:02d}" if i < 60 else f"00{(i - 60) // 60:02d}{(i - 60) % 60:02d}"
        lines += [gga(t, talker="GN"), ck("GNGSA,A,3,04,05,,09,12,,,24,,,,,2.5,1.3,2.1"), ck("GPGSV,1,1,00")]
        if i % 7 == 0:
            lines.append(rmc(t, "161211" if i < 60 else "171211", talker="GN"))
    p = write(tmp_path, lines)
    ref = read_nmea(p)
    for n in (1, 2, 3, 5, 17, 1000):
        res = read_nmea(p, chunk_lines=n)
        assert_frame_equal(res.fixes, ref.fixes, check_exact=False, rel_tol=1e-15)
        assert res.rejects.equals(ref.rejects), n
        assert res.stats["warnings"] == ref.stats["warnings"] == []
    assert ref.fixes.height == 200 and ref.fixes["utc"].is_sorted()
    assert ref.fixes["utc"][-1] == dt.datetime(2011, 12, 17, 0, 2, 19)


def test_time_of_day_forms(tmp_path):
    # usual hhmmss[.f] times (read from the bytes) and other forms (polars expression) in one file;
    # expected values in closed form: hh:mm:ss + decimals as microseconds (7 decimals: rounded)
    times = ["123519", "123520.5", "123521.123456", "123522.1234567", "12:35:23", "1235", "243524",
             "123525.25"]
    lines = [s for t in times for s in (gga(t), rmc(t, "230321"))]
    res = read_nmea(write(tmp_path, lines))
    base = dt.datetime(2021, 3, 23, 12, 35)
    us = [19_000_000, 20_500_000, 21_123_456, 22_123_457, 25_250_000]
    assert res.fixes["utc"].to_list() == [base + dt.timedelta(microseconds=u) for u in us]
    bad = res.rejects.filter(pl.col("reason").str.starts_with("no valid time of day"))
    assert bad["line_no"].to_list() == list(range(9, 15))
    assert set(bad["reason"].to_list()) == {"no valid time of day in GGA", "no valid time of day in RMC"}


def test_several_files_sorted_by_utc_and_gzip(tmp_path):
    a = write(tmp_path, [gga("120010"), rmc("120010", "161211")], "a.nmea")
    b = tmp_path / "b.nmea.gz"
    b.write_bytes(gzip.compress(("\r\n".join([gga("120000"), rmc("120000", "161211")]) + "\r\n").encode()))
    res = read_nmea([a, b])
    assert res.fixes["source_file"].to_list() == [str(b), str(a)]
    assert sniff_nmea(b)


def test_sniff(tmp_path):
    nmea = write(tmp_path, [gga("120000"), rmc("120000", "161211")], "x.txt")
    assert sniff_nmea(nmea)
    samples = {
        "candump.log": "(1436509052.249713) vcan0 044#2A366C2BBA\n(1436509052.449847) vcan0 0F6#7ADFE07BD2\n",
        "trace.asc": "date Sam Sep 30 15:06:13.191 2017\nbase hex  timestamps absolute\n"
                     "   0.015991 CAN 1 Status:chip status error active\n",
        "t.trc": ";$FILEVERSION=1.1\n;$STARTTIME=43000.5\n     1)         1.2  Rx         0300  8  00 00\n",
        "mission.toml": 'vehicle = "equinox-2005"\ndate = "2011-12-16"\n',
        "terrain.geojson": '{"type": "FeatureCollection", "features": []}\n',
        "v.dbc": 'VERSION ""\nBO_ 2364540158 EEC1: 8 Vector__XXX\n SG_ EngSpeed : 24|16@1+ (0.125,0) [0|8031.875] "rpm"\n',
    }
    for name, text in samples.items():
        assert not sniff_nmea(write(tmp_path, text.encode(), name)), name
    assert not sniff_nmea(write(tmp_path, bytes(range(256)) * 50, "bin.dat"))
    assert not sniff_nmea(tmp_path / "missing")
