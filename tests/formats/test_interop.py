"""Files we write read message-for-message identically by rosbags, mcap + mcap-ros2-support and
the Foxglove TypeScript stack (@mcap/core with CRC validation + @foxglove/rosmsg2-serialization).
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from formats.compression import Compression
from formats.reader import SessionReader
from formats.synthetic import ExampleContent, write_example_session

JS_DIR = Path(__file__).resolve().parents[1] / "js"


def plain(value: Any) -> Any:  # noqa: PLR0911  # one return per kind of value
    """A comparable structure: messages -> dicts, arrays/bytes -> lists, numpy scalars -> python."""
    if isinstance(value, np.ndarray):
        return [plain(v) for v in value.tolist()]
    if isinstance(value, bytes | bytearray | memoryview):
        return list(bytes(value))
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, list | tuple):
        return [plain(v) for v in value]
    if isinstance(value, dict):
        if set(value) == {"$bigint"}:
            return int(value["$bigint"])
        return {k: plain(v) for k, v in value.items()}
    if dataclasses.is_dataclass(value):  # rosbags message classes
        # rosbags lists constants (upper case by ROS rules) as fields too: they are not data
        return {
            f.name: plain(getattr(value, f.name))
            for f in dataclasses.fields(value)
            if f.name != "__msgtype__" and not f.name.isupper()
        }
    if hasattr(value, "__slots__"):  # mcap_ros2 dynamic classes
        return {k: plain(getattr(value, k)) for k in value.__slots__}
    return value


def ours(path: Path) -> list[tuple[str, int, int, Any]]:
    with SessionReader(path) as r:
        return [(m.topic, m.log_time_ns, m.publish_time_ns, plain(m.message)) for m in r.messages()]


def by_topic(items: list[tuple[str, int, int, Any]]) -> dict[str, list[tuple[str, int, int, Any]]]:
    """Group per topic, each in log-time order (readers interleave topics differently)."""
    out: dict[str, list[tuple[str, int, int, Any]]] = {}
    for item in items:
        out.setdefault(item[0], []).append(item)
    return {k: sorted(v, key=lambda x: x[1]) for k, v in out.items()}


@pytest.fixture(scope="module", params=[Compression.LZ4, Compression.ZSTD, Compression.NONE])
def written(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> tuple[Path, ExampleContent]:
    path = tmp_path_factory.mktemp("interop") / "s.mcap"
    return path, write_example_session(path, compression=request.param, seed=11, chunk_size=8192)


def test_rosbags_anyreader_agrees(written: tuple[Path, ExampleContent]) -> None:
    path, _ = written
    theirs = []
    with AnyReader([path]) as reader:
        for conn, timestamp, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            theirs.append((conn.topic, timestamp, None, plain(msg)))
    mine = ours(path)
    assert len(theirs) == len(mine) > 300
    a, b = by_topic(mine), by_topic(theirs)
    assert set(a) == set(b)
    for topic in a:  # rosbags exposes only the log time
        assert [(t, lt, m) for t, lt, _, m in a[topic]] == [(t, lt, m) for t, lt, _, m in b[topic]]


def test_mcap_ros2_decoder_agrees(written: tuple[Path, ExampleContent]) -> None:
    path, _ = written
    with path.open("rb") as fh:
        reader = make_reader(fh, validate_crcs=True, decoder_factories=[DecoderFactory()])
        theirs = [
            (c.topic, m.log_time, m.publish_time, plain(d))
            for _, c, m, d in reader.iter_decoded_messages(log_time_order=False)
        ]
    mine = ours(path)
    assert by_topic(mine) == by_topic(theirs)


def test_foxglove_typescript_stack_agrees(written: tuple[Path, ExampleContent]) -> None:
    node = shutil.which("node")
    if node is None:
        pytest.skip("node not found: install Node.js 20+ to run the Foxglove reader stack")
    if not (JS_DIR / "node_modules" / "@mcap" / "core").is_dir():
        pytest.fail(f"JS dependencies missing: run `make js-deps` (npm ci in {JS_DIR})")
    path, _ = written
    result = subprocess.run(
        [node, str(JS_DIR / "dump-mcap.mjs"), str(path)],
        capture_output=True,
        check=False,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr.decode()
    dump = json.loads(result.stdout)
    assert dump["profile"] == "ros2"
    assert dump["streamed"] == len(dump["messages"])
    theirs = [
        (m["topic"], int(m["logTime"]), int(m["publishTime"]), plain(m["message"]))
        for m in dump["messages"]
    ]
    mine = ours(path)
    assert len(mine) == len(theirs)
    assert by_topic(mine) == by_topic(theirs)
