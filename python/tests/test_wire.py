"""The ctypes mirrors against the compiled Rust types: size, alignment, every field's offset,
size and type, the iceoryx2 type names — and a Rust process opening the service a Python one
created, which iceoryx2 allows only when type and settings agree."""

from __future__ import annotations

import copy
import ctypes
import subprocess
import time

import iceoryx2 as iox2
import numpy as np
import pytest

from frsba import live, run, wire

# The ctypes type of each Rust primitive.
PRIMITIVES = {
    "bool": ctypes.c_bool,
    "u8": ctypes.c_uint8,
    "u16": ctypes.c_uint16,
    "u32": ctypes.c_uint32,
    "u64": ctypes.c_uint64,
    "i8": ctypes.c_int8,
    "i16": ctypes.c_int16,
    "i32": ctypes.c_int32,
    "i64": ctypes.c_int64,
    "f32": ctypes.c_float,
    "f64": ctypes.c_double,
}


def _expected_ctype(rust: str):
    """The ctypes type a Rust field type (``[[f64; 8]; 2]``, ``frsba_wire::types::Header``)
    must have in the mirror."""
    rust = rust.strip()
    if rust.startswith("[") and rust.endswith("]"):
        elem, n = rust[1:-1].rsplit(";", 1)
        inner = _expected_ctype(elem)
        return None if inner is None else inner * int(n)
    if rust in PRIMITIVES:
        return PRIMITIVES[rust]
    return getattr(wire, rust.rsplit("::", 1)[-1], None)


def _same_ctype(a, b) -> bool:
    if hasattr(a, "_length_") or hasattr(b, "_length_"):
        return (
            getattr(a, "_length_", None) == getattr(b, "_length_", None)
            and _same_ctype(a._type_, b._type_)
        )
    return a is b


def layout_drift(layout: dict, module=wire) -> list[str]:
    """Every difference between the mirrors of ``module`` and the Rust ``layout``, each
    naming the type and the field: the check the tests below run."""
    drifts = []
    for t in layout["types"]:
        name = t["name"]
        cls = getattr(module, name, None)
        if cls is None or not isinstance(cls, type) or not issubclass(cls, ctypes.Structure):
            drifts.append(f"{name}: no such class in frsba.wire")
            continue
        if ctypes.sizeof(cls) != t["size"]:
            drifts.append(f"{name}: {ctypes.sizeof(cls)} bytes, Rust {t['size']}")
        if ctypes.alignment(cls) != t["align"]:
            drifts.append(f"{name}: aligned to {ctypes.alignment(cls)}, Rust {t['align']}")
        # The name iceoryx2's Python bindings give the service (iceoryx2.type_name).
        got = iox2.get_type_name(cls)
        if got != t["type_name"]:
            drifts.append(f"{name}: iceoryx2 type name {got!r}, Rust {t['type_name']!r}")
        mirror = {n: (getattr(cls, n), c) for n, c in cls._fields_}
        rust_names = [f["name"] for f in t["fields"]]
        for f in t["fields"]:
            if f["name"] not in mirror:
                drifts.append(f"{name}.{f['name']}: missing from the mirror")
                continue
            desc, ctype = mirror[f["name"]]
            if desc.offset != f["offset"]:
                drifts.append(f"{name}.{f['name']}: offset {desc.offset}, Rust {f['offset']}")
            if desc.size != f["size"]:
                drifts.append(f"{name}.{f['name']}: {desc.size} bytes, Rust {f['size']}")
            want = _expected_ctype(f["rust"])
            if want is None or not _same_ctype(ctype, want):
                drifts.append(f"{name}.{f['name']}: ctypes {ctype}, Rust `{f['rust']}`")
        for n in mirror:
            if n not in rust_names and not n.startswith("_gap_"):
                drifts.append(f"{name}.{n}: in the mirror, not in the Rust type")
    return drifts


def test_every_mirror_has_the_rust_layout_and_type_name(layout):
    assert {t["name"] for t in layout["types"]} == {c.__name__ for c in wire.TYPES}
    assert layout_drift(layout) == []


def test_topics_carry_the_types_the_rust_side_names(layout):
    rust = {e["topic"]: e["type"] for e in layout["topic_types"]}
    assert {t: c.__name__ for t, c in wire.TOPIC_TYPES.items()} == rust
    assert set(wire.topic.ALL) | {wire.topic.LOG, wire.topic.BOARD_RAW, wire.topic.STOP} == set(
        rust
    )


def test_the_user_header_is_the_rust_services_unit(layout):
    # iceoryx2's Python bindings give every service the user header "()" of size 0, align 1
    # (publish_subscribe_extensions.publish_subscribe); the Rust services have none: ().
    assert layout["user_header"] == {"type_name": "()", "size": 0, "align": 1}


def test_numpy_dtypes_have_the_mirrors_offsets():
    for cls in wire.TYPES:
        dt = live.dtype(cls)
        assert dt.itemsize == ctypes.sizeof(cls)
        for name, _ in cls._fields_:
            assert dt.fields[name][1] == getattr(cls, name).offset, (cls.__name__, name)


def test_a_moved_field_is_named(layout):
    changed = copy.deepcopy(layout)
    coil = next(t for t in changed["types"] if t["name"] == "CoilSample")
    f = next(f for f in coil["fields"] if f["name"] == "applied_duty")
    f["offset"] += 8
    assert layout_drift(changed) == ["CoilSample.applied_duty: offset 216, Rust 224"]


def test_a_resized_field_is_named(layout):
    changed = copy.deepcopy(layout)
    m = next(t for t in changed["types"] if t["name"] == "MeasurementSample")
    f = next(f for f in m["fields"] if f["name"] == "angle_deg")
    f["rust"], f["size"] = "f32", 4
    drifts = layout_drift(changed)
    assert "MeasurementSample.angle_deg: 8 bytes, Rust 4" in drifts
    assert any(d.startswith("MeasurementSample.angle_deg: ctypes") for d in drifts), drifts


def test_a_renamed_type_and_a_new_field_are_named(layout):
    changed = copy.deepcopy(layout)
    stop = next(t for t in changed["types"] if t["name"] == "StopSample")
    stop["type_name"] = "frsba::EmergencyStop"
    truth = next(t for t in changed["types"] if t["name"] == "TruthSample")
    truth["fields"].append(
        {"name": "coil_on", "offset": 112, "size": 2, "align": 1, "rust": "[u8; 2]"}
    )
    truth["size"] = 120
    drifts = layout_drift(changed)
    assert "StopSample: iceoryx2 type name 'frsba::StopSample', Rust 'frsba::EmergencyStop'" in (
        drifts
    )
    assert "TruthSample.coil_on: missing from the mirror" in drifts
    assert "TruthSample: 112 bytes, Rust 120" in drifts


def test_the_check_command_passes_and_fails_naming_the_drift(repo_root, tmp_path):
    """``wire-mirrors --check`` passes on the committed files, and fails on a copy of
    wire.py whose field moved and whose type was renamed, naming both."""
    from conftest import binary

    ok = subprocess.run(
        [str(binary("wire-mirrors")), "--check"], capture_output=True, text=True, timeout=60
    )
    assert ok.returncode == 0, ok.stderr
    text = (repo_root / "python" / "frsba" / "wire.py").read_text()
    moved = text.replace(
        '("applied_duty", ctypes.c_double * 2),  # offset 216',
        '("applied_duty", ctypes.c_double * 2),  # offset 224',
    ).replace('return "frsba::FitSample"', 'return "frsba::Fit"')
    assert moved != text
    altered = tmp_path / "wire.py"
    altered.write_text(moved)
    bad = subprocess.run(
        [str(binary("wire-mirrors")), "--check", "--wire-py", str(altered)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert bad.returncode != 0
    assert "CoilSample.applied_duty: committed" in bad.stderr, bad.stderr
    assert "FitSample.type_name(): committed" in bad.stderr, bad.stderr


def test_enums_and_constants_are_the_rust_ones():
    assert wire.SourceId.CONTROLLER == 3
    assert wire.EpisodeKind.STAIRCASE == 5
    assert wire.ControllerCode.ARC == 3
    assert wire.Reject.STALE_SEQUENCE == 6
    assert wire.topic.MEASUREMENT == "frsba/sensor/measurement"
    assert wire.HISTORY == wire.SUBSCRIBER_BUFFER - wire.SINK_HEADROOM
    assert wire.doorbell_name("controller") == "frsba/wake/controller"
    assert wire.names.ALL_SERVICES == ("plant-sim", "sensor", "controller", "valve-driver")


def test_text_fields_round_trip_and_cut_at_a_character_boundary():
    s = wire.StopSample()
    wire.set_text(s.reason, "é" * 40)  # 80 bytes into 64: 32 whole characters
    assert wire.text_of(s.reason) == "é" * 32
    wire.set_text(s.reason, "short")
    assert wire.text_of(s.reason) == "short"
    assert bytes(s.reason)[5:] == bytes(59)


def test_a_rust_process_opens_the_service_a_python_port_created(bin_dir, domain):
    """Python creates ``frsba/run/stop`` (with its mirror and the Rust settings) and
    subscribes; ``frsba stop --domain`` opens the same service from Rust and publishes —
    iceoryx2 refuses a port whose type name, size, alignment or settings differ."""
    node = run.join(domain, "pytest-stop")
    sub = (
        live.open_pubsub(node, wire.topic.STOP)
        .subscriber_builder()
        .history_request(wire.HISTORY)
        .create()
    )
    proc = subprocess.Popen(
        [str(bin_dir / "frsba"), "stop", "--domain", domain, "--reason", "from pytest"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    # Received while the Rust publisher lives: iceoryx2 drops what a gone publisher sent.
    got = []
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        while (s := sub.receive()) is not None:
            got.append(wire.StopSample.from_buffer_copy(ctypes.string_at(s.payload_ptr, 112)))
            s.delete()
        if proc.poll() is not None:
            break
        time.sleep(0.005)
    else:
        proc.kill()
    stdout, stderr = proc.communicate(timeout=10)
    assert proc.returncode == 0, stderr
    out = subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)
    assert got, f"no stop sample reached Python: {out.stdout}"
    assert {wire.text_of(g.reason) for g in got} == {"from pytest"}
    assert [g.header.pub_seq for g in got] == list(range(len(got)))
    sub.delete()


def test_python_ports_exchange_samples_in_a_fresh_domain(domain):
    node = run.join(domain, "pytest-pubsub")
    service = live.open_pubsub(node, wire.topic.MEASUREMENT)
    pub = service.publisher_builder().create()
    with live.LiveReader(domain, [wire.topic.MEASUREMENT], name="pytest-reader") as reader:
        for k in range(10):
            m = wire.MeasurementSample()
            m.header.seq = k
            m.header.pub_seq = k
            m.angle_deg = 0.5 * k
            pub.send_copy(m)
        got = reader.poll()[wire.topic.MEASUREMENT]
    assert list(got["header"]["seq"]) == list(range(10))
    np.testing.assert_array_equal(got["angle_deg"], 0.5 * np.arange(10))
    assert live.lost(got) == 0
    cols = live.columns(got)
    assert "header.seq" in cols and "_pad" not in cols
    pub.delete()


@pytest.mark.parametrize("bad", ["", "a b", "x/y"])
def test_a_bad_domain_name_is_named(bad):
    with pytest.raises(run.RunError, match="is not a domain name"):
        run.check_domain(bad)
