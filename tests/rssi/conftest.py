"""Fixtures for the RSSI tests: vendored captures, checked against their recorded sha256."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

RSSI_DATA = Path(__file__).parent.parent / "data" / "rssi"

SHA256 = {
    "tcpdump/ieee802.11_exthdr.pcap": "5d1179c7045f3fe6a4a6621b758ee25c7a8ec1eece9d3d7be707969aa96a5236",
    "tcpdump/ieee802.11_exthdr.out": "2772c22f14dc2eb723dafbceae1436f6e214ba129df33777e4d5c4757152c6fa",
    "tcpdump/ieee802.11_rx-stbc.pcap": "04322b0ee0cf314941e7e30c41378fbe96618a2b3952458dd04b9e8fbd581d75",
    "tcpdump/ieee802.11_rx-stbc.out": "c4f1634efb17aea01e1198cb3886816dd0d2924bffdd775880113d3870678b9a",
    "tcpdump/radiotap-heapoverflow.pcap": "9fcd8a3b22792214bf53f84068a6627f5c9a5f8166c54643b5fa255db38437d2",
    "tcpdump/radiotap-heapoverflow.out": "710cfda3a57fd5659b1c04b83eb6071f6058cc416ee67b99cb60aab61f66ee4a",
    "iw/station_dump_5.19.txt": "aa892c0ed8ff074dda502ba825ea313fdd2cc967d7310ea1e8d5dd0e437f86e2",
    "iw/station_dump_6.17.txt": "97a99e2a0a3b4bce7eb441075d3cb674dce58e8891bc6d520531896a43e82b82",
    "iw/link_5.19.txt": "9db91e50b348b02dc87e2c1d5e000a2bf4ba11cb64f2dee34540e6f9bea10a8d",
    "iw/link_6.7.txt": "b5ba3a69c10d6161715f186a59cb169af409013b93e0449e4e3ba5c9d1b807ca",
    "procfs/net-wireless.txt": "b4b2138a84a5ed4dfb12dbf2bebac1878637355a4d42772ab157e627227291ca",
}


@pytest.fixture
def rssi_fixture():
    """Return a function: relative name -> Path, after checking the file's sha256."""

    def get(name: str) -> Path:
        path = RSSI_DATA / name
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
        assert digest == SHA256[name], f"{path} changed: sha256 {digest}"
        return path

    return get
