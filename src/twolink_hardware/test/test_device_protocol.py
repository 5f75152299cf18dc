"""The device protocol: Python codec properties, the C codec byte for byte on golden
frames, the firmware core's own unit tests, and the schema both sides hash."""
import re

from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st
import pytest

from twolink_core.device import protocol as proto
from twolink_hardware import firmware

T = proto.MsgType
GOLDEN_FIELDS = {
    'hello': (T.HELLO, 1, dict(schema_hash=proto.SCHEMA_HASH)),
    'hello_ack': (T.HELLO_ACK, 2, dict(schema_hash=proto.SCHEMA_HASH, boot_id=0xDEADBEEF,
                                       stream_rate_hz=1000, watchdog_ms=50,
                                       firmware_id=b'twolink-fw-1.0\0\0')),
    'cmd': (T.CMD, 0xFFFF, dict(host_time_us=123456789, pwm1=-255, pwm2=255, enable=3)),
    'cmd_zero': (T.CMD, 0, dict(host_time_us=0, pwm1=0, pwm2=0, enable=0)),
    'state': (T.STATE, 42, dict(mcu_time_us=0xFFFFFFFF, last_cmd_sequence=7, counts1=-1,
                                counts2=2 ** 31 - 1, pwm1=-100, pwm2=100, status=5,
                                rx_errors=3)),
    'state_zero': (T.STATE, 0, dict(mcu_time_us=0, last_cmd_sequence=0, counts1=0,
                                    counts2=0, pwm1=0, pwm2=0, status=0, rx_errors=0)),
    'enable': (T.ENABLE, 3, {}), 'disable': (T.DISABLE, 4, {}),
    'clear_fault': (T.CLEAR_FAULT, 5, {}),
    'terms': (T.TERMS, 6, dict(mcu_time_us=1000, ref_time_us=999, flags=1,
                               **{f'{n}{j}': (-1.5 if j == 1 else 2.0 ** -1074) * (k + 1)
                                  for k, n in enumerate(proto.TERMS_PAIRS) for j in (1, 2)})),
    'config': (T.CONFIG, 7, dict(section=3, joint=1, v1=28.0, v2=0.5, v3=0.05, v4=12.0,
                                 v5=-12.0, v6=1.0, v7=float('inf'), v8=0.0, v9=-0.0)),
    'config_ack': (T.CONFIG_ACK, 8, dict(section=16, joint=1, result=3)),
    'location': (T.LOCATION, 9, dict(location=1, watchdog_ms=1000)),
    'ref': (T.REF, 10, dict(t_us=0xFFFFFFFF, q1=-1.5707963267948966, q2=0.0,
                            qd1=1e-300, qd2=-2.5, qdd1=1e300, qdd2=3.0)),
}


def golden_frames() -> dict[str, bytes]:
    path = firmware.firmware_dir() / 'test' / 'golden_frames.txt'
    out = {}
    for line in path.read_text().splitlines():
        if line and not line.startswith('#'):
            name, hexed = line.split()
            out[name] = bytes.fromhex(hexed)
    return out


def payload_bytes(msg_type, fields) -> bytes:
    fmt, names = proto.LAYOUTS[msg_type]
    import struct
    return struct.pack(fmt, *(fields[n] for n in names))


def test_golden_frames_identical_in_python_and_c():
    golden = golden_frames()
    assert set(golden) == set(GOLDEN_FIELDS)
    for name, (msg_type, seq, fields) in GOLDEN_FIELDS.items():
        assert proto.encode(msg_type, seq, **fields) == golden[name], name
        assert firmware.c_frame_encode(proto.PROTOCOL_VERSION, msg_type, seq,
                                       payload_bytes(msg_type, fields)) == golden[name], name
        frame = proto.decode(golden[name][:-1])
        assert (frame.type, frame.sequence, frame.fields) == (msg_type, seq, fields), name
        code, header, payload = firmware.c_frame_decode(golden[name][:-1])
        assert code == 0 and header == (proto.PROTOCOL_VERSION, msg_type, seq), name
        size = len(payload_bytes(msg_type, fields))
        assert payload[:size] == payload_bytes(msg_type, fields), name


def test_schema_text_and_hash_match_the_firmware():
    header = (firmware.firmware_dir() / 'core' / 'tl_protocol.h').read_text()
    body = header[header.index('#define TL_SCHEMA'):header.index('#define TL_HEADER_SIZE')]
    assert ''.join(re.findall(r'"([^"]*)"', body)) == proto.SCHEMA
    assert firmware.library().tl_schema_hash() == proto.SCHEMA_HASH
    assert firmware.library().tl_crc16(b'123456789', 9) == proto.crc16(b'123456789') == 0x29B1


def test_firmware_core_unit_tests_pass_on_the_host():
    done = firmware.make('test')
    assert done.returncode == 0, done.stdout + done.stderr
    assert 'all checks passed' in done.stdout


state_fields = st.fixed_dictionaries({
    'mcu_time_us': st.integers(0, 2 ** 32 - 1), 'last_cmd_sequence': st.integers(0, 65535),
    'counts1': st.integers(-2 ** 31, 2 ** 31 - 1), 'counts2': st.integers(-2 ** 31, 2 ** 31 - 1),
    'pwm1': st.integers(-255, 255), 'pwm2': st.integers(-255, 255),
    'status': st.integers(0, 65535), 'rx_errors': st.integers(0, 65535)})
cmd_fields = st.fixed_dictionaries({
    'host_time_us': st.integers(0, 2 ** 32 - 1), 'pwm1': st.integers(-32768, 32767),
    'pwm2': st.integers(-32768, 32767), 'enable': st.integers(0, 255)})
doubles = st.floats(allow_nan=False)
ref_fields = st.fixed_dictionaries({'t_us': st.integers(0, 2 ** 32 - 1), **{
    name: doubles for name in proto.LAYOUTS[T.REF][1][1:]}})
terms_fields = st.fixed_dictionaries({
    'mcu_time_us': st.integers(0, 2 ** 32 - 1), 'ref_time_us': st.integers(0, 2 ** 32 - 1),
    'flags': st.integers(0, 65535), **{name: doubles for name in proto.LAYOUTS[T.TERMS][1][3:]}})
config_fields = st.fixed_dictionaries({
    'section': st.integers(0, 255), 'joint': st.integers(0, 255),
    **{name: doubles for name in proto.LAYOUTS[T.CONFIG][1][2:]}})
messages = st.one_of(
    st.tuples(st.just(T.REF), st.integers(0, 65535), ref_fields),
    st.tuples(st.just(T.TERMS), st.integers(0, 65535), terms_fields),
    st.tuples(st.just(T.CONFIG), st.integers(0, 65535), config_fields),
    st.tuples(st.just(T.STATE), st.integers(0, 65535), state_fields),
    st.tuples(st.just(T.CMD), st.integers(0, 65535), cmd_fields),
    st.tuples(st.sampled_from([T.ENABLE, T.DISABLE, T.CLEAR_FAULT]), st.integers(0, 65535),
              st.just({})))


@settings(max_examples=300, deadline=None)
@given(messages)
def test_round_trip_python_and_c_agree(message):
    msg_type, seq, fields = message
    frame = proto.encode(msg_type, seq, **fields)
    assert frame.count(0) == 1 and frame[-1] == 0
    assert proto.decode(frame[:-1]).fields == fields
    assert firmware.c_frame_encode(proto.PROTOCOL_VERSION, msg_type, seq,
                                   payload_bytes(msg_type, fields)) == frame


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(messages, st.binary(max_size=80)), min_size=1, max_size=8))
def test_garbage_between_frames_costs_nothing_but_itself(items):
    stream, sent = b'', []
    for (msg_type, seq, fields), garbage in items:
        stream += garbage + b'\x00' + proto.encode(msg_type, seq, **fields)
        sent.append((msg_type, seq, fields))
    reader = proto.FrameReader()
    got = []
    for i in range(0, len(stream), 7):                  # arbitrary read boundaries
        got += [(f.type, f.sequence, f.fields) for f in reader.feed(stream[i:i + 7])]
    assert got == sent


def test_every_single_bit_flip_is_rejected_by_both_codecs():
    msg_type, seq, fields = GOLDEN_FIELDS['state']
    frame = proto.encode(msg_type, seq, **fields)[:-1]
    for i in range(len(frame)):
        for bit in range(8):
            bad = bytearray(frame)
            bad[i] ^= 1 << bit
            bad = bytes(bad)
            if 0 in bad:            # the flip made a delimiter: two fragments, both bad
                parts = [p for p in bad.split(b'\x00') if p]
            else:
                parts = [bad]
            for part in parts:
                with pytest.raises(proto.FrameError):
                    proto.decode(part)
                assert firmware.c_frame_decode(part)[0] != 0


def test_payload_of_zeros_and_wrong_sizes():
    frame = proto.encode(T.STATE, 0, **GOLDEN_FIELDS['state_zero'][2])
    assert proto.decode(frame[:-1]).counts1 == 0
    import struct
    raw = struct.pack('<BBH', 1, T.CMD, 0) + b'\x00' * 5          # CMD is 9 bytes
    from cobs import cobs
    bad = cobs.encode(raw + struct.pack('<H', proto.crc16(raw)))
    with pytest.raises(proto.FrameError, match='payload of 5 bytes'):
        proto.decode(bad)
    assert firmware.c_frame_decode(bad)[0] == -5           # TL_ERR_SIZE


def test_lpc1768_port_cross_compiles_and_reports_its_size():
    done = firmware.make('lpc1768')
    assert done.returncode == 0, done.stdout + done.stderr
    sizes = re.search(r'^\s*(\d+)\s+(\d+)\s+(\d+)\s+\d+\s+\w+\s+\S*twolink\.elf', done.stdout,
                      re.M)
    assert sizes, done.stdout
    text, data, bss = map(int, sizes.groups())
    print(f'LPC1768 image: {text + data} bytes of flash, {data + bss} bytes of RAM')
    assert text + data < 512 * 1024 and data + bss < 32 * 1024
    image = (firmware.firmware_dir() / 'build' / 'lpc1768' / 'twolink.bin').read_bytes()
    import struct
    assert sum(struct.unpack('<8I', image[:32])) & 0xFFFFFFFF == 0     # boot ROM checksum
