"""Whatever text the iw, /proc and esp-csi parsers are fed, they raise only their documented error."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from daq.protocols.iw_text import IwTextError, parse_iw_link, parse_signal, parse_station_dump
from daq.protocols.procfs_wireless import ProcWirelessError, parse_proc_net_wireless
from daq.protocols.rssi_serial import SerialFormatError, parse_esp_csi

HUGE = "9" * 5000  # past Python's 4300-digit int() limit

ESP_HEADER = "type,id,mac,rssi,rate,sig_mode,noise_floor,channel,local_timestamp,len,data"


def _touch_station(stations) -> None:
    names = ("signal_dbm", "chains_dbm", "signal_avg_dbm", "avg_chains_dbm", "beacon_signal_avg_dbm",
             "last_ack_signal_dbm", "rx_packets", "inactive_ms", "rx_bitrate_mbps", "tx_bitrate_mbps")
    for s in stations:
        for name in names:
            getattr(s, name)  # every decoded number, as a reader would ask for it


@pytest.mark.parametrize("text", [
    f"Station 00:11:22:33:44:55 (on wlan0)\n\tsignal:\t{HUGE} dBm\n",
    f"Station 00:11:22:33:44:55 (on wlan0)\n\tsignal:\t-40 [{HUGE}, -41] dBm\n",
    f"Station 00:11:22:33:44:55 (on wlan0)\n\trx packets:\t{HUGE}\n",
    f"Station 00:11:22:33:44:55 (on wlan0)\n\tLink {HUGE}:\n\t\tsignal: -40 dBm\n",
])
def test_huge_integers_in_a_station_dump(text: str) -> None:
    with pytest.raises(IwTextError, match="digits"):
        _touch_station(parse_station_dump(text))


@pytest.mark.parametrize("text", [
    f"Connected to 00:11:22:33:44:55 (on wlan0)\n\tfreq: {HUGE}\n",
    f"Connected to 00:11:22:33:44:55 (on wlan0)\n\tRX: 1 bytes ({HUGE} packets)\n",
    f"Connected to 00:11:22:33:44:55 (on wlan0)\n\tsignal: {HUGE} dBm\n",
])
def test_huge_integers_in_iw_link(text: str) -> None:
    with pytest.raises(IwTextError, match="digits"):
        parse_iw_link(text)


@pytest.mark.parametrize(("line", "header"), [
    ("CSI_DATA,1,aa:bb:cc:dd:ee:ff,-40,11,1,-95,6,100,0,\"[1,2]\"", ESP_HEADER + ",\"x\0"),
    ("CSI_DATA,1,aa:bb:cc:dd:ee:ff,-40\0", ESP_HEADER),
    (f"CSI_DATA,1,aa:bb:cc:dd:ee:ff,{HUGE},11,1,-95,6,100,0,x", ESP_HEADER),
    ("CSI_DATA,\"unterminated", ESP_HEADER),
])
def test_malformed_esp_csi(line: str, header: str) -> None:
    with pytest.raises(SerialFormatError):
        parse_esp_csi(line, header)


_pieces = st.sampled_from(["Station 00:11:22:33:44:55 (on wlan0)", "Connected to 00:11:22:33:44:55",
                           "\tsignal:\t", " dBm", " [", ", ", "]", "\tLink ", ":", "\n", "\t",
                           "freq: ", "RX: 3 bytes (", " packets)", "rx bitrate:\t", " MBit/s",
                           "-", "1", "42", HUGE, "\x00", "é", "CSI_DATA", ",", "\"", "wlan0: ",
                           "0000", " 70.  -40.  -256", "Inter-|", "\r"])
_texts = st.lists(_pieces, max_size=40).map("".join) | st.text(max_size=200)


@settings(max_examples=150, deadline=None, derandomize=True)
@given(_texts)
def test_fuzzed_text_raises_only_documented_errors(text: str) -> None:
    for parse, family in ((lambda t: _touch_station(parse_station_dump(t)), IwTextError),
                          (parse_iw_link, IwTextError), (parse_signal, IwTextError),
                          (parse_proc_net_wireless, ProcWirelessError),
                          (lambda t: parse_esp_csi(t, ESP_HEADER), SerialFormatError),
                          (lambda t: parse_esp_csi("CSI_DATA,1,aa,-4", t), SerialFormatError)):
        try:
            parse(text)
        except family:
            pass
