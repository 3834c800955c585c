"""iw text and /proc/net/wireless parsers against fixtures in the tools' own formats."""

from __future__ import annotations

import pytest

from daq.protocols.iw_text import IwTextError, parse_iw_link, parse_signal, parse_station_dump
from daq.protocols.procfs_wireless import ProcWirelessError, parse_proc_net_wireless

STATION = (
    "Station 02:ca:ff:ee:00:02 (on wlan0)\n\tinactive time:\t40 ms\n\trx packets:\t31613\n"
    "\tsignal:  \t-14 [-17, -18] dBm\n\tsignal avg:\t-14 [-17, -18] dBm\n"
    "\tbeacon signal avg:\t-15 dBm\n\ttx bitrate:\t6.0 MBit/s\n\tlast ack signal:-16 dBm\n"
    "\tMFP:\t\tno\n\tbeacon interval:100\n\tconnected time:\t4321 seconds\n"
)


def _check_station(st) -> None:
    assert st.mac == "02:ca:ff:ee:00:02" and st.iface == "wlan0"
    assert st.signal_dbm == -14 and st.chains_dbm == (-17, -18)
    assert st.signal_avg_dbm == -14 and st.avg_chains_dbm == (-17, -18)
    assert st.rx_packets == 31613 and st.inactive_ms == 40
    assert st.beacon_signal_avg_dbm == -15 and st.last_ack_signal_dbm == -16
    assert st.tx_bitrate_mbps == 6.0 and st.fields["beacon interval"] == "100"


def test_station_example_inline_tabs_and_spaces() -> None:
    (st,) = parse_station_dump(STATION)
    _check_station(st)
    spaced = STATION.replace("\t", "    ")
    (st2,) = parse_station_dump(spaced)
    _check_station(st2)


@pytest.mark.parametrize("name", ["iw/station_dump_5.19.txt", "iw/station_dump_6.17.txt"])
def test_station_dump_both_key_orders(rssi_fixture, name: str) -> None:
    stations = parse_station_dump(rssi_fixture(name).read_text())
    _check_station(stations[0])


def test_link_blocks_attach_and_tables_are_skipped(rssi_fixture) -> None:
    a, b = parse_station_dump(rssi_fixture("iw/station_dump_6.17.txt").read_text())
    assert sorted(a.links) == [0, 1]
    assert a.links[0]["address"] == "02:ca:ff:ee:10:02"
    assert parse_signal(a.links[0]["signal"]) == (-20, (-21, -23))
    assert a.signal_dbm == -14  # the link's signal did not overwrite the station's
    assert b.mac == "02:ca:ff:ee:00:03" and b.signal_dbm == -71 and b.chains_dbm == ()
    assert b.rx_packets == 77 and b.tx_bitrate_mbps == 1.0
    assert "TID" not in " ".join(b.fields)


@pytest.mark.parametrize("name", ["iw/link_5.19.txt", "iw/link_6.7.txt"])
def test_iw_link_old_and_new_freq(rssi_fixture, name: str) -> None:
    link = parse_iw_link(rssi_fixture(name).read_text())
    assert link is not None and link.state == "connected" and link.bssid == "00:13:10:85:fe:01"
    assert link.freq_mhz == 2447 and link.signal_dbm == -50 and link.ssid == "AndroidWifi"
    assert link.rx_bitrate_mbps == 72.2 and link.rx_packets == 210087 and not link.implausible


def test_iw_link_other_states() -> None:
    assert parse_iw_link("Not connected.\n") is None
    ibss = parse_iw_link("Joined IBSS 02:11:22:33:44:55 (on wlan1)\n\tfreq: 2412\n\tsignal: -61 dBm\n")
    assert ibss is not None and ibss.state == "ibss" and ibss.iface == "wlan1" and ibss.signal_dbm == -61
    odd = parse_iw_link("Connected to 00:13:10:85:fe:01 (on wlan0)\n\tsignal: 36 dBm\n")
    assert odd is not None and odd.signal_dbm == 36 and odd.implausible
    with pytest.raises(IwTextError, match="unexpected first line"):
        parse_iw_link("command failed: No such device (-19)\n")


def test_procfs_fixture(rssi_fixture) -> None:
    rows = parse_proc_net_wireless(rssi_fixture("procfs/net-wireless.txt").read_text())
    w0, w1 = rows
    assert (w0.iface, w0.status, w0.link, w0.level_dbm, w0.noise_dbm) == ("wlan0", 1, 2, 3, 4)
    assert (w0.nwid, w0.crypt, w0.frag, w0.retry, w0.misc, w0.missed_beacon) == (5, 6, 7, 8, 9, 10)
    assert (w1.iface, w1.status, w1.link, w1.level_dbm, w1.noise_dbm) == ("wlan1", 16, 9, 8, 7)
    assert (w1.nwid, w1.crypt, w1.frag, w1.retry, w1.misc, w1.missed_beacon) == (6, 5, 4, 3, 2, 1)
    assert w0.updated == (True, True, True) and w1.updated == (False, True, True)


def test_procfs_real_rows_and_no_bss() -> None:
    head = ("Inter-| sta-|   Quality        |   Discarded packets               | Missed | WE\n"
            " face | tus | link level noise |  nwid  crypt   frag  retry   misc | beacon | 22\n")
    text = head + ("wlp2s0: 0000   69.  -41.  -256        0      0      0      0     81        0\n"
                   "  eth1: 0000    5.  -56.  -91.       0      1      0      0      0        0\n"
                   "  mon0: 0000    0     0     0        0      0      0      0      0        0\n")
    a, b, c = parse_proc_net_wireless(text)
    assert (a.level_dbm, a.link, a.noise_dbm, a.warnings) == (-41, 69, None, ())
    assert (b.level_dbm, b.noise_dbm) == (-56, -91) and b.warnings  # pre-cfg80211 link scale
    assert c.no_bss and "no BSS" in c.warnings
    with pytest.raises(ProcWirelessError, match="line 3"):
        parse_proc_net_wireless(head + "wlan0: 0000 garbage\n")
