"""The secure bus, door by door, tried by raw Zenoh clients against a TLS router with passwords and access control:
nobody without credentials gets in, and only the controller moves the robot (robot_io, the twin, is real)."""

from __future__ import annotations

import contextlib
import json
import os
import stat
import subprocess
import sys
import threading

import pytest
import zenoh

import ur5_fake
from conftest import ROOT, dlo, dlo_process, stop_process, wait_until
from schemas import keys
from schemas.messages import (EndEffectorState, GoalResponse, GoalShape, RobotFault, RobotRequest, UnlockProtectiveStop,
                             VelocityCommand)
from schemas.tasks import task_spec
from secure_bus import flush, fresh_credentials, open_raw, secure_router
from services.bus import Bus, BusConfig
from services.bus.acl import ROLES
from services.bus.config import ca_dir_of, role_config_file
from services.bus.exposure import arm_refusal, exposure_refusal
from services.robot_io.service import ServiceConfig, serve
from services.robot_io.ur5.backend import UR5Robot
from services.robot_io.ur5.config import ArmFrame, FixedEnd, TableFile, UR5Config

FAST = [0.05, 0.0, 0.3, -0.05, 0.0, 0.0]
"""A command that visibly moves the twin's ends (m/s, rad/s)."""


class Watch:
    """What the robot says (states) and the controller answers (goal responses), seen by the viewer."""

    def __init__(self, bus: Bus):
        self.lock = threading.Lock()
        self.states: list[EndEffectorState] = []
        self.responses: list[GoalResponse] = []
        bus.subscribe(keys.ROBOT_STATE, self._add(self.states))
        bus.subscribe(keys.GOAL_RESPONSE, self._add(self.responses))

    def _add(self, into):
        def add(msg):
            with self.lock:
                into.append(msg)
        return add

    def steps(self) -> int:
        with self.lock:
            return max((s.step for s in self.states), default=-1)

    def commanded(self, seq: int) -> list[EndEffectorState]:
        with self.lock:
            return [s for s in self.states if s.command_seq == seq]

    def answered(self, goal_id: str) -> list[GoalResponse]:
        with self.lock:
            return [r for r in self.responses if r.goal_id == goal_id]


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    """Router, robot_io (twin, lockstep) and controller, each with its own role; the viewer watches."""
    with contextlib.ExitStack() as stack:
        sec = stack.enter_context(secure_router(tmp_path_factory.mktemp("credentials")))
        services = [("robot_io", ["robot-io", "--task", "2d", "--clock", "sim"]),
                    ("controller", ["controller", "--task", "2d", "--clock", "sim", "--dlo", "test"])]
        for role, args in services:
            proc = dlo_process(*args, "--bus-config", str(sec.file(role)), stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
            stack.callback(stop_process, proc)
        session = stack.enter_context(zenoh.open(BusConfig.from_file(sec.file("viewer")).zenoh_config()))
        bus = Bus(session, "sim")
        stack.callback(bus.undeclare_all)
        watch = Watch(bus)
        assert bus.wait_alive("robot_io", 30) and bus.wait_alive("controller", 30)
        assert wait_until(lambda: watch.states, 10)
        yield sec, watch


def refused(config: dict) -> bool:
    try:
        open_raw(config).close()
    except zenoh.ZError:
        return True
    return False


@pytest.mark.stack
def test_plain_tcp_to_the_tls_port_is_refused(stack):
    sec, _ = stack
    config = sec.config("controller")
    del config["transport"]["link"]["tls"]
    config["connect"]["endpoints"] = [f"tcp/127.0.0.1:{sec.port}"]
    assert refused(config)


@pytest.mark.stack
def test_tls_without_credentials_is_refused(stack):
    sec, _ = stack
    config = sec.config("controller")
    del config["transport"]["auth"]
    assert refused(config)


@pytest.mark.stack
def test_a_wrong_password_is_refused(stack):
    sec, _ = stack
    config = sec.config("controller")
    config["transport"]["auth"]["usrpwd"]["password"] += "x"
    assert refused(config)
    other = sec.config("viewer")["transport"]["auth"]["usrpwd"]["password"]
    config["transport"]["auth"]["usrpwd"]["password"] = other  # another role's password
    assert refused(config)
    assert not refused(sec.config("controller"))  # the right one gets in


def test_with_mtls_a_user_needs_its_own_certificate_as_well_as_its_password(tmp_path):
    credentials = tmp_path / "credentials"
    with secure_router(credentials, fresh_credentials(credentials, mtls=True)) as sec:
        controller = sec.config("controller")
        assert not refused(controller)  # its certificate (CN controller, the stack's CA) and its password
        bare = json.loads(json.dumps(controller))
        for key in ("enable_mtls", "connect_certificate_base64", "connect_private_key_base64"):
            del bare["transport"]["link"]["tls"][key]
        assert refused(bare)  # the right password alone
        viewers = sec.config("viewer")["transport"]["link"]["tls"]
        swapped = json.loads(json.dumps(controller))
        swapped["transport"]["link"]["tls"]["connect_private_key_base64"] = viewers["connect_private_key_base64"]
        assert refused(swapped)  # a certificate with another user's key
        borrowed = json.loads(json.dumps(controller))
        borrowed["transport"]["link"]["tls"].update({k: viewers[k] for k in ("connect_certificate_base64",
                                                                             "connect_private_key_base64")})
        with open_raw(sec.config("robot_io")) as robot_io:  # borrowed: the viewer's certificate, the controller's
            got: list = []                                     # password; it connects with neither's rights
            robot_io.declare_subscriber("dlo/sim/robot/command", got.append)
            flush(robot_io)
            with open_raw(borrowed) as session:
                session.put("dlo/sim/robot/command", b"{}")
                flush(session)
            with open_raw(controller) as session:
                session.put("dlo/sim/robot/command", b"{}")
                flush(session)
            assert wait_until(lambda: len(got) == 1, 5) and len(got) == 1  # only the controller's own put arrived
    assert b"PRIVATE KEY" not in (credentials / "router" / "clients-ca.crt").read_bytes()  # the CA's key stays in DIR-ca


@pytest.mark.stack
def test_the_viewer_cannot_put_a_goal(stack):
    sec, watch = stack
    goal = GoalShape(goal_id="from-viewer", positions=[[3.0, 0.0]], targets=[0])
    probe = GoalShape(goal_id="from-operator", positions=[[3.0, 0.0]], targets=[0])  # rejected: outside
    before = watch.steps()
    with open_raw(sec.config("viewer")) as viewer, open_raw(sec.config("operator")) as operator:
        viewer.put("dlo/sim/goal", goal.to_json_bytes())
        flush(viewer)
        operator.put("dlo/sim/goal", probe.to_json_bytes())
        assert wait_until(lambda: watch.answered("from-operator"), 10)  # the controller listens
    assert not watch.answered("from-viewer") and watch.steps() == before


@pytest.mark.stack
@pytest.mark.parametrize("role", sorted(set(ROLES) - {"controller"}))
def test_only_the_controller_puts_velocity_commands(stack, role):
    sec, watch = stack
    seq = 10_000 + sorted(ROLES).index(role)
    before = watch.steps()
    with open_raw(sec.config(role)) as intruder, open_raw(sec.config("controller")) as controller:
        intruder.put("dlo/sim/robot/command", VelocityCommand(task="2d", seq=seq, goal_id=f"by-{role}",
                                                              r_dot=FAST).to_json_bytes())
        flush(intruder)
        probe = VelocityCommand(task="2d", seq=seq + 100, goal_id=f"probe-{role}", r_dot=[0.0] * 6)
        controller.put("dlo/sim/robot/command", probe.to_json_bytes())
        assert wait_until(lambda: watch.commanded(probe.seq), 10)  # robot_io listens
    assert not watch.commanded(seq)
    (stepped,) = watch.commanded(probe.seq)
    assert stepped.step == before + 1 and not any(stepped.r_dot_applied)  # only the probe's zero step


@pytest.mark.stack
def test_the_credentials_files_are_private_and_complete(stack):
    sec, _ = stack
    for role in (*ROLES, "router"):
        mode = stat.S_IMODE(os.stat(sec.file(role)).st_mode)
        assert mode == 0o600, (role, oct(mode))
        zenoh.Config.from_file(str(sec.file(role)))  # a complete configuration Zenoh loads
    for secret in (sec.credentials / "router/router.key", sec.credentials / "router/passwords.txt",
                   ca_dir_of(sec.credentials) / "ca.key"):
        assert stat.S_IMODE(os.stat(secret).st_mode) == 0o600
    assert not (sec.credentials / "ca").exists()  # the CA is not beside the roles' folders
    for folder in (sec.credentials, *(sec.credentials / r for r in (*ROLES, "router")), ca_dir_of(sec.credentials)):
        assert stat.S_IMODE(os.stat(folder).st_mode) == 0o700, folder
    for role in ROLES:
        cfg = BusConfig.from_file(sec.file(role))
        assert cfg.mode == "client" and cfg.connect == [sec.endpoint]
    with pytest.raises(ValueError, match="client mode"):
        BusConfig.from_file(sec.file("viewer"), mode="peer")


def test_a_revoked_user_and_a_rotated_password_are_refused_once_the_router_restarts(tmp_path):
    credentials = tmp_path / "credentials"
    endpoint = fresh_credentials(credentials)
    old_operator = json.loads((credentials / "operator" / "zenoh.json5").read_text())
    old_viewer = json.loads((credentials / "viewer" / "zenoh.json5").read_text())  # a copy kept by whoever had it
    for args in (("revoke", "viewer"), ("rotate", "operator")):
        done = dlo("credentials", args[0], "--dir", str(credentials), args[1], timeout=60)
        assert done.returncode == 0, done.stdout + done.stderr
        assert "password" not in done.stdout.lower().replace("new password for", "")
    assert not (credentials / "viewer").exists()
    with secure_router(credentials, endpoint) as sec:
        assert refused(old_viewer) and refused(old_operator)
        assert not refused(sec.config("operator")) and not refused(sec.config("controller"))


def test_secure_by_default_off_loopback():
    assert exposure_refusal(["tcp/127.0.0.1:7447", "tcp/[::1]:7447"], authenticated=False, insecure=False) == ""
    why = exposure_refusal(["tcp/0.0.0.0:7447"], authenticated=False, insecure=False)
    assert "TLS" in why and "authentication" in why and "--insecure" in why
    assert "authentication" in exposure_refusal(["tls/10.0.0.5:7447"], authenticated=False, insecure=False)
    assert exposure_refusal(["tls/10.0.0.5:7447"], authenticated=True, insecure=False) == ""
    assert exposure_refusal(["tcp/0.0.0.0:7447"], authenticated=False, insecure=True) == ""


def test_real_arms_are_driven_only_from_a_bus_that_knows_who_is_on_it(tmp_path):
    plain = BusConfig(mode="client", connect=["tcp/127.0.0.1:7447"]).zenoh_config()
    assert "refusing to drive real arms" in arm_refusal(plain, insecure=False)
    assert arm_refusal(plain, insecure=True) == ""
    fresh_credentials(tmp_path / "pw")
    fresh_credentials(tmp_path / "certs", mtls=True)
    for made in ("pw", "certs"):
        role = BusConfig.from_file(role_config_file(tmp_path / made, "robot_io")).zenoh_config()
        assert arm_refusal(role, insecure=False) == ""
    bare = json.loads(role_config_file(tmp_path / "pw", "robot_io").read_text())
    del bare["transport"]["auth"]  # TLS, but no user: the router may let anyone in
    assert "refusing" in arm_refusal(zenoh.Config.from_json5(json.dumps(bare)), insecure=False)


def test_the_router_says_why_it_will_not_listen_off_loopback():
    proc = dlo_process("router", "--listen", "tcp/0.0.0.0:7447", stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                       text=True, env={"DLO_CREDENTIALS": "", "DLO_INSECURE": ""})
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 2 and "refusing to listen on tcp/0.0.0.0:7447" in err and "--insecure" in err, err


@contextlib.contextmanager
def ur5_robot_io(sec, rig: str):
    """robot_io on a fake UR arm (tests/ur5_fake.py), in this process, as the robot_io role; yields the arm."""
    arm = ur5_fake.FakeArm(f"ur-secure-{rig}")
    table = TableFile(arms=[ArmFrame()], fixed_ends=[FixedEnd(end=1, pos_m=[0.3, 0.0, 0.02])])
    robot = UR5Robot(UR5Config(hosts=[arm.host], table=table), task_spec("real2d"), driver=ur5_fake.fake_driver())
    stop = threading.Event()
    thread = threading.Thread(target=serve, args=(robot, ServiceConfig(), BusConfig.from_file(sec.file("robot_io"), rig=rig),
                                                  stop))
    thread.start()
    try:
        yield arm, robot
    finally:
        stop.set()
        thread.join(20)
        ur5_fake.ARMS.pop(arm.host, None)
    assert not thread.is_alive()


class Driver:
    """Streams velocity commands of one goal at 10 Hz as the controller role, like the controller does."""

    def __init__(self, session: zenoh.Session, rig: str):
        self.session, self.key = session, f"dlo/{rig}/robot/command"
        self.goal_id, self.seq = "", 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.run)

    def run(self) -> None:
        while not self.stop.wait(0.1):
            self.seq += 1
            self.session.put(self.key, VelocityCommand(task="real2d", seq=self.seq, goal_id=self.goal_id,
                                                       r_dot=[0.01, 0.0, 0.0]).to_json_bytes())


def viewer_and_robot_io(es: contextlib.ExitStack, sec, rig: str):
    """A viewer's Bus on `rig` and a UR5 robot_io on a fake arm there, up: (bus, arm, robot)."""
    viewer = es.enter_context(zenoh.open(BusConfig.from_file(sec.file("viewer"), rig=rig).zenoh_config()))
    bus = Bus(viewer, rig)
    es.callback(bus.undeclare_all)
    arm, robot = es.enter_context(ur5_robot_io(sec, rig))
    assert bus.wait_alive("robot_io", 30)
    return bus, arm, robot


def moving_speedl(arm, since: int = 0) -> int:
    return sum(any(v != 0 for v in args[0]) for args in arm.args("speedL")[since:])


@pytest.mark.stack
def test_only_the_operator_clears_a_fault_and_clearing_does_not_resume_the_goal(stack):
    sec, _ = stack
    rig = "ur"
    with contextlib.ExitStack() as es:
        bus, arm, robot = viewer_and_robot_io(es, sec, rig)
        health = []
        bus.subscribe(keys.HEALTH, health.append)
        driver = Driver(es.enter_context(open_raw(sec.config("controller"))), rig)
        driver.goal_id = "g1"
        driver.thread.start()
        es.callback(driver.thread.join)
        es.callback(driver.stop.set)
        assert wait_until(lambda: moving_speedl(arm) > 0, 10)
        arm.protective_stop()
        assert wait_until(lambda: "protective stop" in robot.fault, 5)
        arm.release_protective_stop()  # released on the pendant; still latched in robot_io until cleared
        for role in sorted(set(ROLES) - {"operator"}):
            with open_raw(sec.config(role)) as intruder:
                replies = list(intruder.get(f"dlo/{rig}/robot/clear", payload=b"{}", timeout=1.0))
            assert replies == [] and robot.fault, role
        after_fault = len(arm.args("speedL"))
        with open_raw(sec.config("operator")) as operator:
            replies = list(operator.get(f"dlo/{rig}/robot/clear", payload=b"{}", timeout=10.0))
        assert [r.ok is not None for r in replies] == [True] and robot.fault == ""
        assert wait_until(lambda: any("interrupted by a fault" in h.detail for h in health), 5)
        assert moving_speedl(arm, after_fault) == 0  # the interrupted goal does not move again
        driver.goal_id = "g2"
        assert wait_until(lambda: moving_speedl(arm, after_fault) > 0, 5)  # a new goal does


@pytest.mark.stack
def test_only_the_safety_role_unlocks_a_protective_stop_and_who_asked_is_recorded(stack):
    sec, _ = stack
    rig = "ul"
    with contextlib.ExitStack() as es:
        bus, arm, robot = viewer_and_robot_io(es, sec, rig)
        faults = []
        bus.subscribe(keys.ROBOT_FAULT, faults.append)
        arm.protective_stop()
        assert wait_until(lambda: "protective stop" in robot.fault, 5)
        request = UnlockProtectiveStop(operator="alice").to_json_bytes()
        for role in sorted(set(ROLES) - {"safety"}):
            with open_raw(sec.config(role)) as intruder:
                replies = list(intruder.get(f"dlo/{rig}/robot/unlock", payload=request, timeout=1.0))
            assert replies == [], role
        with open_raw(sec.config("safety")) as safety:
            replies = list(safety.get(f"dlo/{rig}/robot/unlock", payload=request, timeout=10.0))
        reply = RobotFault.model_validate_json(replies[0].ok.payload.to_bytes())
        assert "5 s after the stop" in reply.detail and robot.fault     # too soon: refused, still latched
        assert "dashboard.unlockProtectiveStop" not in arm.names()
        assert wait_until(lambda: any("unlock requested by alice" in f.detail for f in faults), 5)


@pytest.mark.stack
def test_the_readme_operator_snippet_works(stack):
    sec, watch = stack
    readme = (ROOT / "README.md").read_text()
    snippet = next(block for block in readme.split("```python\n")[1:] if "credentials/operator/zenoh.json5" in block)
    code = snippet.split("```")[0].replace('"credentials/operator/zenoh.json5"', repr(str(sec.file("operator"))))
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and '"goal_id":"g1"' in done.stdout, done.stdout + done.stderr
    with open_raw(sec.config("operator")) as operator:  # the goal may run: end it
        operator.put("dlo/sim/goal/cancel", b'{"goal_id": "g1"}')


@pytest.mark.stack
@pytest.mark.parametrize("role", sorted(set(ROLES) - {"operator"}))
def test_only_the_operator_resets_or_homes_the_robot(stack, role):
    sec, watch = stack
    responses = []
    with contextlib.ExitStack() as es:
        session = es.enter_context(zenoh.open(BusConfig.from_file(sec.file("viewer")).zenoh_config()))
        bus = Bus(session, "sim")
        es.callback(bus.undeclare_all)
        bus.subscribe(keys.ROBOT_RESPONSE, responses.append)
        intruder = es.enter_context(open_raw(sec.config(role)))
        operator = es.enter_context(open_raw(sec.config("operator")))
        for op in ("reset", "home"):
            intruder.put(f"dlo/sim/robot/{op}", RobotRequest(request_id=f"by-{role}").to_json_bytes())
        flush(intruder)
        operator.put("dlo/sim/robot/reset", RobotRequest(request_id=f"probe-{role}").to_json_bytes())
        assert wait_until(lambda: any(r.request_id == f"probe-{role}" for r in responses), 10)  # robot_io listens
    assert not [r for r in responses if r.request_id == f"by-{role}"]


def live_tokens(session: zenoh.Session) -> set[str]:
    return {str(r.ok.key_expr) for r in session.liveliness().get("dlo/sim/alive/**", timeout=2.0) if r.ok is not None}


@pytest.mark.parametrize("role", ["vision", "recorder", "estimator"])
def test_a_service_holds_only_its_own_liveliness_token(stack, role):
    sec, _ = stack
    others = [s for s in ("controller", "robot_io", "estimator", "vision", "recorder") if s != role]
    with open_raw(sec.config(role)) as intruder, open_raw(sec.config("viewer")) as viewer:
        before = live_tokens(viewer)
        tokens = [intruder.liveliness().declare_token(f"dlo/sim/alive/{name}") for name in others]
        own = intruder.liveliness().declare_token(f"dlo/sim/alive/{role}")
        flush(intruder)
        assert wait_until(lambda: f"dlo/sim/alive/{role}" in live_tokens(viewer), 5)  # its own is seen
        assert live_tokens(viewer) - {f"dlo/sim/alive/{role}"} == before  # the forged ones are not
        for t in (*tokens, own):
            t.undeclare()


def test_a_service_puts_only_its_own_health_and_the_operator_not_the_controllers_answers(stack):
    sec, _ = stack
    seen: list[str] = []
    with open_raw(sec.config("viewer")) as viewer, open_raw(sec.config("recorder")) as recorder, \
            open_raw(sec.config("operator")) as operator:
        viewer.declare_subscriber("dlo/sim/**", lambda s: seen.append(f"{s.key_expr} {s.payload.to_string()}"))
        flush(viewer)
        recorder.put("dlo/sim/health/robot_io", '{"service":"robot_io","state":"running","detail":"forged"}')
        for key in ("goal/outcome", "goal/response"):
            operator.put(f"dlo/sim/{key}", '{"goal_id":"forged","success":true,"accepted":true,"result":"succeeded"}')
        flush(recorder)
        flush(operator)
        recorder.put("dlo/sim/health/recorder", '{"service":"recorder","state":"running","detail":"probe"}')
        operator.put("dlo/sim/goal/cancel", '{"goal_id":"probe"}')
        assert wait_until(lambda: any("probe" in s and "health/recorder" in s for s in seen)
                          and any("goal/cancel" in s for s in seen), 5)
    assert not [s for s in seen if "forged" in s], seen


def test_a_late_subscriber_gets_the_publishers_history_on_a_secure_bus(stack):
    """Zenoh's advanced publisher and subscriber keys (…/@adv/…) are granted: history reaches a late joiner."""
    sec, _ = stack
    got: list[int] = []
    with contextlib.ExitStack() as es:
        publisher = Bus(es.enter_context(zenoh.open(BusConfig.from_file(sec.file("robot_io"), rig="hist").zenoh_config())),
                        "hist")
        es.callback(publisher.undeclare_all)
        pub = publisher.publisher(keys.ROBOT_FAULT)
        for i in range(5):
            pub.put(RobotFault(backend="twin", fault=f"f{i}"))
        late = Bus(es.enter_context(zenoh.open(BusConfig.from_file(sec.file("recorder"), rig="hist").zenoh_config())),
                   "hist")
        es.callback(late.undeclare_all)
        late.subscribe_history("dlo/hist/**", lambda s: got.append(s.payload.to_string()), lambda miss: None)
        assert wait_until(lambda: len(got) == 5, 10), got


def test_a_command_numbered_10_18_does_not_lock_out_the_controllers_own(stack):
    sec, watch = stack
    with open_raw(sec.config("controller")) as controller:
        def put(seq: int, goal_id: str) -> None:
            controller.put("dlo/sim/robot/command", VelocityCommand(task="2d", seq=seq, goal_id=goal_id,
                                                                    r_dot=[0.0] * 6).to_json_bytes())
        put(700, "running")
        assert wait_until(lambda: watch.commanded(700), 10)
        put(10**18, "lock")  # another goal's number: not the running goal's business
        put(10**18 - 1, "running")  # the running goal's own, leaping: refused
        put(701, "running")
        assert wait_until(lambda: watch.commanded(701), 10)  # the controller's own is applied
    assert not watch.commanded(10**18 - 1)


def test_operators_by_name_act_on_their_own_rig_only_and_a_revoked_one_is_refused_at_once(tmp_path):
    credentials = tmp_path / "credentials"
    endpoint = fresh_credentials(credentials)
    dlo_cli = lambda *args: dlo("credentials", *args, "--dir", str(credentials), timeout=60)  # noqa: E731
    for name, rig in (("alice", "cell-a"), ("bob", "cell-b")):
        made = dlo_cli("add-operator", name, "--rig", rig)
        assert made.returncode == 0 and f"operator {name} on {rig}" in made.stdout, made.stdout + made.stderr
    assert dlo_cli("add-operator", "viewer").returncode != 0  # a role's name is not an operator's
    seen: list[str] = []
    with secure_router(credentials, endpoint) as sec, open_raw(sec.config("viewer")) as viewer:
        viewer.declare_subscriber("dlo/**", lambda s: seen.append(str(s.key_expr)))
        alice = open_raw(sec.config("alice"))
        try:
            peeked: list[str] = []
            alice.declare_subscriber("dlo/cell-b/**", lambda s: peeked.append(str(s.key_expr)))
            flush(alice)
            alice.put("dlo/cell-b/robot/reset", b'{"request_id": "from-a"}')  # another rig's
            alice.put("dlo/cell-a/goal/outcome", b'{"goal_id": "x"}')  # the controller's answer
            with open_raw(sec.config("bob")) as bob:
                bob.put("dlo/cell-b/robot/home", b'{"request_id": "probe"}')
                flush(bob)
            alice.put("dlo/cell-a/robot/reset", b'{"request_id": "probe"}')
            flush(alice)
            assert wait_until(lambda: {"dlo/cell-b/robot/home", "dlo/cell-a/robot/reset"} <= set(seen), 5)
            assert "dlo/cell-b/robot/reset" not in seen and "dlo/cell-a/goal/outcome" not in seen, seen
            assert "dlo/cell-b/robot/home" not in peeked  # nor may she read rig B (her own put she sees locally)
            revoked = sec.config("alice")
            done = dlo_cli("revoke", "alice")
            assert done.returncode == 0 and "revoked alice" in done.stdout, done.stdout + done.stderr
            assert wait_until(lambda: refused(revoked), 10)  # the router started again without her
            assert not refused(sec.config("bob")) and not refused(sec.config("operator"))
        finally:
            alice.close()
