"""The ULog writer against pyulog, PX4's reference reader: layouts, every type, definitions, strings, syncs."""

from __future__ import annotations

import io
import struct

import numpy as np
import pytest
from pyulog import ULog

from mavquad.mavlink.flight_log import TOPICS
from mavquad.ulog import MAGIC, SYNC_MAGIC, Topic, ULogWriter

# PX4's vehicle_attitude.msg in full, and the format line PX4's logger writes for it
PX4_ATTITUDE = Topic("vehicle_attitude", [("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"),
                                          ("float[4]", "q"), ("float[4]", "delta_q_reset"),
                                          ("uint8_t", "quat_reset_counter")])
PX4_ATTITUDE_FORMAT = ("vehicle_attitude:uint64_t timestamp;uint64_t timestamp_sample;float[4] q;"
                       "float[4] delta_q_reset;uint8_t quat_reset_counter;uint8_t[7] _padding0;")

# one field of every ULog type, declared in an order PX4's generator must rearrange
MIXED = Topic("mixed_types", [("uint64_t", "timestamp"), ("bool", "flag"), ("int8_t", "i8"), ("double", "d"),
                              ("uint16_t", "u16"), ("char[6]", "label"), ("float[3]", "v"), ("int16_t", "i16"),
                              ("int64_t", "i64"), ("uint32_t", "u32"), ("int32_t", "i32"), ("uint8_t", "u8")])


def _mixed(t_us: int, k: int) -> tuple[object, ...]:
    """A sample of MIXED in declaration order (arrays inline)."""
    return (t_us, k % 2 == 0, -k, k / 3, 1000 + k, b"a", b"b", b"c", b"d", b"e", b"f", 0.5 * k, -0.5 * k, 2.0,
            -300 - k, -(2**40) - k, 2**31 + k, -(2**30) - k, 200 + k)


def _write(topics, samples, texts=(), *, info=None, params=None, start_us=1000) -> bytes:
    out = io.BytesIO()
    w = ULogWriter(out, start_us, topics, info or {}, params or {})
    for msg_id, values in samples:
        w.data(msg_id, values)
    for level, t_us, text in texts:
        w.text(level, t_us, text)
    w.sync()
    return out.getvalue()


def test_layout_is_px4s_generator():
    assert PX4_ATTITUDE.format == PX4_ATTITUDE_FORMAT
    assert PX4_ATTITUDE.size == 49 and PX4_ATTITUDE.padding == 7  # 56-byte struct, 49 bytes logged
    outputs = Topic("actuator_outputs", [("uint64_t", "timestamp"), ("uint32_t", "noutputs"), ("float[16]", "output")])
    assert outputs.format == ("actuator_outputs:uint64_t timestamp;uint32_t noutputs;float[16] output;"
                              "uint8_t[4] _padding0;")
    names = [f for _, _, f in MIXED.fields]  # by element size, largest first, declaration order within a size
    assert names == ["timestamp", "d", "i64", "v", "u32", "i32", "u16", "i16", "flag", "i8", "label", "u8"]
    assert MIXED.size == 8 + 8 + 8 + 12 + 4 + 4 + 2 + 2 + 1 + 1 + 6 + 1 and MIXED.padding == 7


@pytest.mark.parametrize("fields,fragment", [
    ([("float", "x")], "first field"),
    ([("uint64_t", "timestamp"), ("float16", "x")], "unknown field type"),
    ([("uint64_t", "timestamp"), ("float[0]", "x")], "unknown field type"),
    ([("uint64_t", "timestamp"), ("float", "X")], "bad field name"),
    ([("uint64_t", "timestamp"), ("float", "_padding1")], "bad field name"),
    ([("uint64_t", "timestamp"), ("float", "x"), ("bool", "x")], "duplicate"),
    ([("uint64_t", "timestamp"), ("double[9000]", "x")], "do not fit"),
])
def test_bad_layouts_refused(fields, fragment):
    with pytest.raises(ValueError, match=fragment):
        Topic("bad_topic", fields)


def test_every_type_round_trips_through_pyulog():
    samples = [(0, _mixed(2000 + 1000 * k, k)) for k in range(5)]
    raw = _write([MIXED], samples)
    ulog = ULog(io.BytesIO(raw))
    assert not ulog.file_corruption
    assert ulog.message_formats["mixed_types"].fields[-1] == ("uint8_t", MIXED.padding, "_padding0")
    data = ulog.get_dataset("mixed_types").data
    assert list(data["timestamp"]) == [2000, 3000, 4000, 5000, 6000]
    k = np.arange(5)
    np.testing.assert_array_equal(data["flag"], k % 2 == 0)
    np.testing.assert_array_equal(data["i8"], -k)
    np.testing.assert_allclose(data["d"], k / 3, rtol=0, atol=0)
    np.testing.assert_array_equal(data["u16"], 1000 + k)
    assert bytes(data[f"label[{i}]"][0] for i in range(6)) == b"abcdef"
    np.testing.assert_allclose(data["v[1]"], -0.5 * k)
    np.testing.assert_array_equal(data["i16"], -300 - k)
    np.testing.assert_array_equal(data["i64"], -(2**40) - k)
    np.testing.assert_array_equal(data["u32"], 2**31 + k)
    np.testing.assert_array_equal(data["i32"], -(2**30) - k)
    np.testing.assert_array_equal(data["u8"], 200 + k)
    assert data["d"].dtype == np.float64 and data["v[0]"].dtype == np.float32 and data["i64"].dtype == np.int64


def test_header_definitions_strings_and_sync():
    info = {"sys_name": "mavquad", "ver_hw": "SITL", "ver_sw_release": ("uint32_t", 0x00010040),
            "time_ref_utc": ("int32_t", -3600)}
    params = {"MIS_TAKEOFF_ALT": 2.5, "SDLOG_MODE": 0, "SYS_AUTOSTART": 4001}
    texts = [(6, 2500, "Armed"), (4, 2600, "Disarming denied: vehicle in the air"), (2, 2700, "Vehicle crashed")]
    raw = _write([PX4_ATTITUDE], [(0, (2000, 1990, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 3))], texts,
                 info=info, params=params, start_us=1234)
    assert raw[:7] == MAGIC and raw[7] == 1 and struct.unpack("<Q", raw[8:16])[0] == 1234
    assert raw[16:19] == struct.pack("<HB", 40, ord("B"))  # flag bits first, fixed offset
    assert raw.endswith(struct.pack("<HB", 8, ord("S")) + SYNC_MAGIC)
    ulog = ULog(io.BytesIO(raw))
    assert not ulog.file_corruption and ulog.start_timestamp == 1234
    assert ulog.msg_info_dict == {"sys_name": "mavquad", "ver_hw": "SITL", "ver_sw_release": 0x00010040,
                                  "time_ref_utc": -3600}
    assert ulog.get_version_info() == (0, 1, 0, 64)
    assert ulog.initial_parameters == params
    assert isinstance(ulog.initial_parameters["SDLOG_MODE"], int)
    assert [(m.log_level_str(), m.timestamp, m.message) for m in ulog.logged_messages] == [
        ("INFO", 2500, "Armed"), ("WARNING", 2600, "Disarming denied: vehicle in the air"),
        ("CRITICAL", 2700, "Vehicle crashed")]
    data = ulog.get_dataset("vehicle_attitude").data
    assert data["q[0]"][0] == 1.0 and data["quat_reset_counter"][0] == 3


def test_data_messages_leave_out_the_trailing_padding():
    raw = _write([PX4_ATTITUDE], [(0, (2000, 1990, *[0.0] * 8, 0))])
    d_message = struct.pack("<HBH", 2 + 49, ord("D"), 0)
    assert d_message in raw and raw.index(d_message) + 3 + 2 + 49 == raw.index(struct.pack("<HB", 8, ord("S")))


def test_wrong_values_are_refused():
    out = io.BytesIO()
    w = ULogWriter(out, 0, [PX4_ATTITUDE], {}, {})
    with pytest.raises(ValueError, match="expected 11 values"):
        w.data(0, (1, 2, 3))
    with pytest.raises(struct.error):
        w.data(0, (-1, 0, *[0.0] * 8, 0))  # a negative uint64
    with pytest.raises(ValueError, match="level"):
        w.text(8, 0, "no such level")
    with pytest.raises(ValueError, match="not an integer type"):
        ULogWriter(io.BytesIO(), 0, [], {"x": ("float", 1)}, {})
    with pytest.raises(ValueError, match="bad ULog key"):
        ULogWriter(io.BytesIO(), 0, [], {}, {"BAD NAME": 1})


def test_the_vehicle_topics_use_px4_names_and_timestamp_first():
    names = [t.name for t in TOPICS]
    assert len(set(names)) == len(names)
    samples = []
    for msg_id, topic in enumerate(TOPICS):
        values = [1000 * (msg_id + 1)] + [0] * (topic.n_values - 1)
        samples.append((msg_id, values))
    ulog = ULog(io.BytesIO(_write(TOPICS, samples)))
    assert not ulog.file_corruption
    assert {d.name for d in ulog.data_list} == set(names)
    for topic in TOPICS:
        fields = ulog.message_formats[topic.name].fields
        assert fields[0] == ("uint64_t", 0, "timestamp")
        assert [f for f in fields if not f[2].startswith("_padding")] == list(topic.fields)
