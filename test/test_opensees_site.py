"""The OpenSees genericClient site without ROS: the trial policy and the DoF map, and a real
openseespy client against the in-process server (``sstp_ros.site``, docs/opensees.md)."""

from __future__ import annotations

import socket
import threading

import numpy as np
import pytest
from site_helpers import RawClient, opensees_result, opensees_run

from sstp_ros.config import load_experiment
from sstp_ros.site import server
from sstp_ros.site.session import (
    ITERATION_HINT,
    DofMap,
    Session,
    ps_initial_tangents,
)
from sstp_ros.site.wire import Action, WireError

CONFIG = "config/structure_2dof.yaml"
STEPS = 200


class LinearBackend:
    """Ideal actuators on linear springs: force = k * du (a test backend; over DDS the PS
    node's ``loopback`` device plays this part)."""

    def __init__(self, k_act: np.ndarray) -> None:
        self.k = np.asarray(k_act, dtype=float)

    def impose(self, du: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        du = np.array(du, dtype=float)
        return du, self.k * du


def two_dof_session(allow_iterations: bool = False) -> Session:
    cfg = load_experiment(CONFIG)
    k = ps_initial_tangents(cfg)
    return Session(DofMap.from_experiment(cfg), k, LinearBackend(k), allow_iterations)


class CountingBackend(LinearBackend):
    def __init__(self, k):
        super().__init__(k)
        self.imposed: list[np.ndarray] = []

    def impose(self, du):
        self.imposed.append(np.array(du))
        return super().impose(du)


def test_a_repeated_trial_is_no_command_and_a_second_change_is_an_iteration():
    cfg = load_experiment(CONFIG)
    k = ps_initial_tangents(cfg)
    backend = CountingBackend(k)
    s = Session(DofMap.from_experiment(cfg), k, backend)
    # CentralDifference: the new displacement, commit; the next step repeats it (new v, a)
    s.set_trial(np.array([0.001, 0.003]), 0.0)
    s.commit()
    s.set_trial(np.array([0.001, 0.003]), 0.001)
    np.testing.assert_allclose(s.force(), [-k[0] * 0.002, k[0] * 0.002])  # q = (-r, r)
    assert len(backend.imposed) == 1 and backend.imposed[0] == pytest.approx([0.002])
    s.set_trial(np.array([0.002, 0.005]), 0.001)  # this step's change: a new command
    assert len(backend.imposed) == 2
    with pytest.raises(WireError, match="CentralDifference") as err:
        s.set_trial(np.array([0.0021, 0.005]), 0.001)  # changed again before commit
    assert str(err.value) == ITERATION_HINT and len(backend.imposed) == 2
    assert s.counters.as_dict() | {"opensees_time_s": 0} == {
        "trials": 4, "imposed_trials": 2, "repeated_trials": 1, "iterations": 1, "commits": 1,
        "force_requests": 1, "opensees_time_s": 0}


def test_dof_map_of_a_two_actuator_frame_and_its_stiffness():
    cfg = load_experiment("config/structure_frame2.yaml")  # storey1 [ground, 0], storey2 [0, 1]
    dof_map = DofMap.from_experiment(cfg)
    np.testing.assert_array_equal(dof_map.B, [[1, 0], [-1, 1]])
    k = ps_initial_tangents(cfg)
    np.testing.assert_allclose(dof_map.stiffness(k), [[k[0] + k[1], -k[1]], [-k[1], k[1]]])
    with_ground = DofMap.from_experiment(cfg, ("ground", 0, 1))  # a 3-node element
    np.testing.assert_array_equal(with_ground.B, [[0, 1, 0], [0, -1, 1]])
    with pytest.raises(ValueError, match="structure DoF 1, which no basic DoF carries"):
        DofMap.from_experiment(cfg, (0,))
    s = Session(dof_map, k, LinearBackend(k))
    assert not s.matrix(Action.GET_DAMP).any() and not s.matrix(Action.GET_MASS).any()


def serve_in_thread(session: Session, udp: bool = False):
    """The ROS-free server on a free port; (port, results list, log lines, thread)."""
    listener = server.listen("127.0.0.1", 0, udp)
    port = listener.getsockname()[1]
    results, lines = [], []

    def run():
        channel = server.accept(listener, udp, lines.append, timeout=60)
        results.append(server.run_test(channel, listener, session, lines.append))
        listener.close()

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return port, results, lines, thread


@pytest.mark.parametrize("udp", [False, True], ids=["tcp", "udp"])
def test_opensees_generic_client_equals_its_zero_length_elastic(tmp_path, udp):
    """The wire facts against openseespy 3.7.1.2 itself: a genericClient answered by a linear
    spring is OpenSees's own zeroLength Elastic to the last bit, over TCP and UDP."""
    port, results, _, thread = serve_in_thread(two_dof_session(), udp)
    spec = {"config": CONFIG, "vp": 0.4, "tp": 1.0, "steps": STEPS}
    generic = opensees_run(tmp_path, "generic", ps="generic", port=port, udp=udp, **spec)
    elastic = opensees_run(tmp_path, "elastic", ps="elastic", **spec)
    u_elastic = opensees_result(elastic, tmp_path, "elastic")
    u_generic = opensees_result(generic, tmp_path, "generic")
    thread.join(30)
    r = results[0]
    assert r["ok"], r["reason"]
    np.testing.assert_allclose(u_generic, u_elastic, rtol=0, atol=1e-9 * abs(u_elastic).max())
    assert abs(u_elastic).max() > 1e-3  # the pulse moved it
    # two setTrialResponse per step, the second one repeated by the next step
    assert (r["imposed_trials"], r["commits"], r["iterations"]) == (STEPS, STEPS, 0)
    assert r["repeated_trials"] == r["trials"] - STEPS


def test_newmark_iterations_are_refused_or_imposed_and_counted(tmp_path):
    spec = {"config": CONFIG, "vp": 0.4, "tp": 1.0, "steps": 50, "integrator": "Newmark"}
    port, results, _, thread = serve_in_thread(two_dof_session())
    refused = opensees_run(tmp_path, "refused", ps="generic", port=port, **spec)
    thread.join(30)
    # OpenSees's TCP_Socket loops on a closed connection (read() returns 0 for ever): the
    # refused client does not end by itself (docs/opensees.md)
    refused.kill()
    refused.communicate()
    assert not results[0]["ok"] and results[0]["reason"] == ITERATION_HINT
    assert results[0]["imposed_trials"] == 1 and results[0]["iterations"] == 1

    port, results, _, thread = serve_in_thread(two_dof_session(allow_iterations=True))
    generic = opensees_run(tmp_path, "generic", ps="generic", port=port, **spec)
    elastic = opensees_run(tmp_path, "elastic", ps="elastic", **spec)
    u_elastic = opensees_result(elastic, tmp_path, "elastic")
    u_generic = opensees_result(generic, tmp_path, "generic")
    thread.join(30)
    r = results[0]
    # on a linear spring Newton converges in one correction (the next is a repeat, up to
    # round-off): iterations are the round-off ones, each imposed and counted
    assert r["ok"] and r["iterations"] >= 1 and r["commits"] == 50
    assert r["imposed_trials"] == 50 + r["iterations"]
    np.testing.assert_allclose(u_generic, u_elastic, rtol=0, atol=1e-9 * abs(u_elastic).max())


def test_bad_clients_end_the_test_with_one_line_and_a_second_client_is_refused():
    # garbage on the port: 44 bytes that are no handshake
    port, results, _, thread = serve_in_thread(two_dof_session())
    with socket.create_connection(("127.0.0.1", port)) as sock:
        sock.sendall(b"GET / HTTP/1.1\r\nHost: localhost\r\n\r\n".ljust(44, b"x"))
        thread.join(30)
    assert "is not a genericClient's" in results[0]["reason"]
    # sizes that do not fit the experiment: 3 basic DoFs for a 2-DoF map
    port, results, _, thread = serve_in_thread(two_dof_session())
    client = RawClient(port, n=3)
    client.handshake()
    thread.join(30)
    assert results[0]["reason"] == ("the genericClient element has 3 basic DoFs, the site's DoF "
                                    "map has 2 (see --dofs and the experiment's specimen)")
    # a disconnect mid-test, and a second client while the first is connected
    port, results, lines, thread = serve_in_thread(two_dof_session())
    client = RawClient(port)
    client.handshake()
    client.steps(0, 5)
    with socket.create_connection(("127.0.0.1", port)) as second:
        second_address = "{}:{}".format(*second.getsockname())
        assert second.recv(1) == b""  # closed by the site at once
    client.steps(5, 10)  # the first test is untouched
    client.send(int(Action.GET_INITIAL_STIFF))
    client.reply()  # read: a socket closed with an unread answer resets the connection
    client.close()
    thread.join(30)
    r = results[0]
    assert r["reason"].startswith(f"client {r['client']} closed the connection")
    assert (r["imposed_trials"], r["refused_clients"]) == (9, 1)  # step 0 is the rest state
    assert lines == [f"refused a second client from {second_address}: one connection at a "
                     f"time (serving {r['client']})"]
    # garbage after a good handshake
    port, results, _, thread = serve_in_thread(two_dof_session())
    client = RawClient(port)
    client.handshake()
    client.sock.sendall(np.full(256, np.nan).tobytes())
    thread.join(30)
    assert "has no action code (element 0 = nan)" in results[0]["reason"]
    client.close()
