"""The daq MAVLink 2 dialect (`daq.xml`), generated with pymavlink's mavgen on first use.

The generated module is cached per dialect hash under `$XDG_CACHE_HOME/daq/mavlink/` (or
`~/.cache/daq/mavlink/`), so nothing generated is committed and an edit of the XML regenerates it.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import io
import os
import shutil
import sys
import tempfile
import threading
from functools import lru_cache
from pathlib import Path
from types import ModuleType

DIALECT_XML = Path(__file__).with_name("daq.xml")
_lock = threading.Lock()


def _cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "daq" / "mavlink"


def _included_xml() -> list[Path]:
    """The pymavlink message definitions that daq.xml includes (common -> standard -> minimal)."""
    import pymavlink

    folder = Path(pymavlink.__file__).parent / "dialects" / "v20"
    return [folder / name for name in ("common.xml", "standard.xml", "minimal.xml")]


@lru_cache(maxsize=1)
def load_dialect() -> ModuleType:
    """The generated Python module of the daq dialect (MAVLink 2)."""
    from pymavlink.generator import mavgen

    included = _included_xml()
    xml_bytes = DIALECT_XML.read_bytes() + b"".join(p.read_bytes() for p in included)
    digest = hashlib.sha256(xml_bytes).hexdigest()[:16]
    target = _cache_dir() / f"daq_{digest}.py"
    with _lock:
        if not target.exists():
            target.parent.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory() as tmp:
                shutil.copy(DIALECT_XML, Path(tmp) / "daq.xml")
                for path in included:
                    shutil.copy(path, Path(tmp) / path.name)
                opts = mavgen.Opts(
                    output=str(Path(tmp) / "daq_dialect"),
                    wire_protocol="2.0",
                    language="Python3",
                    validate=False,
                )
                log = io.StringIO()
                with contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
                    ok = mavgen.mavgen(opts, [str(Path(tmp) / "daq.xml")])
                if not ok:
                    raise RuntimeError(f"mavgen failed on {DIALECT_XML}:\n{log.getvalue()}")
                generated = Path(tmp) / "daq_dialect.py"
                tmp_target = target.with_suffix(f".{os.getpid()}.tmp")
                shutil.copy(generated, tmp_target)
                os.replace(tmp_target, target)
    name = f"daq_mavlink_{digest}"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, target)
    if spec is None or spec.loader is None:
        raise ImportError(f"cannot load generated dialect {target}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module
