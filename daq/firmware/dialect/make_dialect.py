"""Write the antenna MAVLink dialect: every enum of minimal/standard/common, four messages.

Usage: make_dialect.py OUT.xml

The message definitions are copied verbatim from the XML shipped in the installed pymavlink,
so the subset is wire-identical to `common` (same field order and CRC_EXTRA).
"""

from __future__ import annotations

import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pymavlink

SOURCES = ("minimal.xml", "standard.xml", "common.xml")
MESSAGES = ("HEARTBEAT", "SERVO_OUTPUT_RAW", "COMMAND_LONG", "COMMAND_ACK")


def build(out: Path) -> None:
    xml_dir = Path(pymavlink.__file__).parent / "dialects" / "v20"
    enums: dict[str, ET.Element] = {}
    messages: dict[str, ET.Element] = {}
    for name in SOURCES:
        root = ET.parse(xml_dir / name).getroot()
        for enum in root.iter("enum"):
            merged = enums.get(enum.get("name", ""))
            if merged is None:
                enums[enum.get("name", "")] = enum
            else:  # an enum extended by a later file: append its entries
                merged.extend(e for e in enum if e.tag == "entry")
        for message in root.iter("message"):
            if message.get("name") in MESSAGES:
                messages[message.get("name", "")] = message
    missing = [m for m in MESSAGES if m not in messages]
    if missing:
        raise SystemExit(f"make_dialect: messages {missing} not found in {xml_dir}")
    root = ET.Element("mavlink")
    ET.SubElement(root, "version").text = "3"
    ET.SubElement(root, "dialect").text = "0"
    enums_el = ET.SubElement(root, "enums")
    enums_el.extend(enums.values())
    messages_el = ET.SubElement(root, "messages")
    messages_el.extend(sorted(messages.values(), key=lambda m: int(m.get("id", "0"))))
    out.parent.mkdir(parents=True, exist_ok=True)
    ET.ElementTree(root).write(out, encoding="utf-8", xml_declaration=True)


if __name__ == "__main__":
    if len(sys.argv) != 2:
        raise SystemExit("usage: make_dialect.py OUT.xml")
    build(Path(sys.argv[1]))
