"""External vision over MAVLink (PX4's EKF2 external-vision input): a companion computer, here
pymavlink, feeds the vehicle's position itself with VISION_POSITION_ESTIMATE or ODOMETRY while
the simulator's own motion capture is switched off (`--sensor faults.position_lost=0`). The
estimator aligns on the companion's fixes, arming is then accepted, and the vehicle holds its
position on them; without them arming is refused."""

import math
import threading
import time

from conftest import (MAV_RESULT_ACCEPTED, command_long, recv_until, wait_heartbeat)

ARM = 400
MAV_FRAME_LOCAL_NED = 1


class Companion:
    """Streams a fixed NED pose at `hz` on its own connection until stopped."""

    def __init__(self, conn, kind, pos=(0.0, 0.0, 0.0), yaw=0.3, hz=30.0):
        self.conn, self.kind, self.pos, self.yaw, self.period = conn, kind, pos, yaw, 1.0 / hz
        self.stop = threading.Event()
        self.sent = 0
        self.thread = threading.Thread(target=self.run, daemon=True)

    def run(self):
        x, y, z = self.pos
        cov = [float("nan")] * 21
        cov[0] = cov[6] = cov[11] = 1e-4
        cov[20] = 1e-3
        q = [math.cos(self.yaw / 2), 0.0, 0.0, math.sin(self.yaw / 2)]
        while not self.stop.is_set():
            # A few mm of jitter: a frozen stream (bit-identical fixes) is refused as stuck.
            j = 0.002 * math.sin(self.sent * 1.7)
            us = int(time.monotonic() * 1e6)
            if self.kind == "vision":
                self.conn.mav.vision_position_estimate_send(us, x + j, y, z, 0.0, 0.0, self.yaw,
                                                            cov, 0)
            else:
                self.conn.mav.odometry_send(us, MAV_FRAME_LOCAL_NED, 12, x + j, y, z, q,
                                            0.0, 0.0, 0.0, 0.0, 0.0, 0.0, cov, cov, 0, 0, 0)
            self.sent += 1
            time.sleep(self.period)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join(2.0)


def vision_sitl(sitl_factory):
    sitl = sitl_factory(speed=1, extra=["--sensor", "faults.position_lost=0"])
    conn = sitl.connect()
    assert wait_heartbeat(conn, 10.0) is not None
    return sitl, conn


def arm_result(conn):
    ack = command_long(conn, ARM, (1,), 2.0)
    assert ack is not None, "no COMMAND_ACK to ARM"
    return ack.result


def test_no_position_source_refuses_arming(sitl_factory):
    _, conn = vision_sitl(sitl_factory)
    time.sleep(1.0)
    assert arm_result(conn) != MAV_RESULT_ACCEPTED
    status = recv_until(conn, "ESTIMATOR_STATUS", 3.0)
    assert status is not None and not status.flags & 16, status


def check_companion_feeds_the_estimator(sitl_factory, kind):
    sitl, conn = vision_sitl(sitl_factory)
    companion_conn = sitl.connect(link="gcs", source_system=1, source_component=197)
    # udpin: pymavlink learns where to send from the vehicle's first datagram.
    assert wait_heartbeat(companion_conn, 10.0) is not None
    with Companion(companion_conn, kind, pos=(1.0, -2.0, 0.0), yaw=0.3):
        valid = recv_until(conn, "ESTIMATOR_STATUS", 10.0, lambda m: m.flags & 16)
        assert valid is not None, "the estimator never reported an absolute horizontal position"
        lpos = recv_until(conn, "LOCAL_POSITION_NED", 3.0)
        assert lpos is not None
        assert abs(lpos.x - 1.0) < 0.05 and abs(lpos.y + 2.0) < 0.05, lpos
        att = recv_until(conn, "ATTITUDE", 3.0)
        assert att is not None and abs(att.yaw - 0.3) < 0.05, att
        assert arm_result(conn) == MAV_RESULT_ACCEPTED
        command_long(conn, ARM, (0,), 2.0)


def test_vision_position_estimate_feeds_the_estimator(sitl_factory):
    check_companion_feeds_the_estimator(sitl_factory, "vision")


def test_odometry_feeds_the_estimator(sitl_factory):
    check_companion_feeds_the_estimator(sitl_factory, "odometry")
