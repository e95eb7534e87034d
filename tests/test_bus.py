"""Bus specs, the embedded bus (private namespace), and the socketcan path."""

from __future__ import annotations

import json
import textwrap

import pytest
from hypothesis import given
from hypothesis import strategies as st

from dbc.bus.netns import namespace_argv
from dbc.bus.spec import (
    DEFAULT_MULTICAST_GROUP,
    BusSpecError,
    HostNamespaceRefused,
    non_loopback_interfaces,
    open_bus,
    parse_bus_spec,
    socketcan_available,
)
from tests.conftest import REPO, run, script


def test_parse_specs():
    assert parse_bus_spec("socketcan:vcan0").channel == "vcan0"
    s = parse_bus_spec("udp_multicast")
    assert (s.interface, s.channel) == ("udp_multicast", DEFAULT_MULTICAST_GROUP)
    s = parse_bus_spec("udp_multicast:239.74.163.9,port=43200")
    assert s.channel == "239.74.163.9" and s.options == {"port": 43200}
    assert parse_bus_spec("virtual:x").interface == "virtual"
    assert str(parse_bus_spec("socketcan:can0,bitrate=500000")) == "socketcan:can0,bitrate=500000"


@pytest.mark.parametrize("bad", ["", "kvaser:0", "socketcan", "udp_multicast:1.2.3.4,port"])
def test_bad_specs_are_clear_errors(bad):
    with pytest.raises(BusSpecError):
        parse_bus_spec(bad)


@given(st.text(max_size=40))
def test_spec_parser_never_crashes(text):
    try:
        parse_bus_spec(text)
    except BusSpecError:
        pass


def test_virtual_bus_delivers_to_others_not_self():
    import can

    a, b = open_bus("virtual:t_bus"), open_bus("virtual:t_bus")
    try:
        a.send(can.Message(arbitration_id=0x12, data=b"\x01", is_extended_id=False))
        assert b.recv(1.0).arbitration_id == 0x12
        assert a.recv(0.05) is None
    finally:
        a.shutdown()
        b.shutdown()


def test_multicast_refuses_the_host_namespace():
    if not non_loopback_interfaces():
        pytest.skip("this namespace has only loopback: there is no host interface to protect")
    with pytest.raises(HostNamespaceRefused, match="canbus run"):
        open_bus("udp_multicast")


def test_multicast_in_private_namespace_behaves_like_vcan():
    """Three nodes: each sees the others' frames in order, never its own; nothing else exists."""
    code = textwrap.dedent(
        """
        import json, socket, can
        from dbc.bus.spec import open_bus
        buses = [open_bus("udp_multicast") for _ in range(3)]
        for i, b in enumerate(buses):
            for k in range(50):
                b.send(can.Message(arbitration_id=0x100 + i, data=bytes([k]), is_extended_id=False))
        got = []
        for b in buses:
            seen = []
            while (m := b.recv(0.2)) is not None:
                seen.append([m.arbitration_id, m.data[0]])
            got.append(seen)
        ifaces = [n for _, n in socket.if_nameindex()]
        ttl = buses[0]._multicast._socket.getsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL)
        for b in buses:
            b.shutdown()
        print(json.dumps({"got": got, "ifaces": ifaces, "ttl": ttl}))
        """
    )
    res = run(namespace_argv([script("python"), "-c", code]), timeout=60)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["ifaces"] == ["lo"] and out["ttl"] == 0
    for i, seen in enumerate(out["got"]):
        ids = {fid for fid, _ in seen}
        assert 0x100 + i not in ids, "a node received its own frame"
        assert len(seen) == 100
        for other in ids:
            assert [k for fid, k in seen if fid == other] == list(range(50))


def test_socketcan_path():
    ok, why = socketcan_available()
    if not ok:
        with pytest.raises(BusSpecError, match="no SocketCAN"):
            open_bus("socketcan:vcan0")
        pytest.skip(f"SocketCAN unavailable here: {why}; tools/uml/uml-run gives a real vcan0")
    import can

    try:
        a, b = open_bus("socketcan:vcan0"), open_bus("socketcan:vcan0")
    except BusSpecError as exc:
        pytest.skip(f"AF_CAN exists but vcan0 is not up ({exc}); run tools/setup-vcan0.sh")
    try:
        a.send(can.Message(arbitration_id=0x12, data=b"\x01", is_extended_id=False))
        assert b.recv(1.0).arbitration_id == 0x12
        assert a.recv(0.05) is None
    finally:
        a.shutdown()
        b.shutdown()


def test_vcan_setup_script_is_valid_shell():
    path = REPO / "tools" / "setup-vcan0.sh"
    assert path.exists()
    res = run(["bash", "-n", str(path)])
    assert res.returncode == 0, res.stderr
    text = path.read_text()
    assert "modprobe vcan" in text and "type vcan" in text


def test_multicast_drain_does_not_stop_at_own_frames():
    """recv(timeout=0) must skip the node's own looped-back frames, not report 'empty'
    while other nodes' frames are still queued (the ECU drains this way every cycle)."""
    code = textwrap.dedent(
        """
        import json, time, can
        from dbc.bus.spec import open_bus
        me, other = open_bus("udp_multicast"), open_bus("udp_multicast")
        for k in range(20):
            me.send(can.Message(arbitration_id=0x200, data=bytes([k]), is_extended_id=False))
            other.send(can.Message(arbitration_id=0x300, data=bytes([k]), is_extended_id=False))
        time.sleep(0.2)
        got = []
        while (m := me.recv(timeout=0.0)) is not None:
            got.append(m.arbitration_id)
        me.shutdown(); other.shutdown()
        print(json.dumps(got))
        """
    )
    res = run(namespace_argv([script("python"), "-c", code]), timeout=60)
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout.strip().splitlines()[-1]) == [0x300] * 20
