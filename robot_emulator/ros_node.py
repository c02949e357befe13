"""A rospy node that serves the Baxter interfaces the client uses (emulated, see ``baxter.py``).

Publishes ``/robot/state``, ``/robot/joint_states``, endpoint and gripper states and the hand
camera images; subscribes to enable, joint and gripper commands; serves the IK services --
all with the project's generated ``baxter_core_msgs`` (so md5 sums are checked by ROS itself).
Usage: ``python -m robot_emulator.ros_node`` (needs a running ``roscore``).
"""

from __future__ import annotations

import argparse
import threading

from robot.backends.baxter_ros import topics
from robot.backends.rospy_backend import from_dict, msg_class, to_dict
from robot_emulator.baxter import FakeBaxter

__all__ = ["main"]

CAMERA_HZ = 10.0
QUEUE_SIZE = 10
READY_LINE = "fake baxter ready"


def main(argv: list[str] | None = None) -> int:
    """Run the emulated Baxter node until shut down."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--name", default="fake_baxter")
    args = ap.parse_args(argv)
    import rospy

    rospy.init_node(args.name, disable_signals=True)
    pubs: dict[str, object] = {}
    lock = threading.Lock()

    def publish(topic: str, mtype: str, msg: dict) -> None:
        cls = msg_class(mtype)
        with lock:
            pub = pubs.get(topic)
            if pub is None:
                pub = pubs[topic] = rospy.Publisher(topic, cls, queue_size=QUEUE_SIZE)
        pub.publish(from_dict(cls, msg))

    baxter = FakeBaxter(publish)
    t = topics("left")
    subscriptions = {t["enable"][0]: t["enable"][1]}
    for limb in ("left", "right"):
        tl = topics(limb)
        subscriptions[tl["joint_command"][0]] = tl["joint_command"][1]
        subscriptions[tl["gripper_command"][0]] = tl["gripper_command"][1]
        subscriptions[tl["speed_ratio"][0]] = tl["speed_ratio"][1]
    handles = baxter.handles()
    for topic, mtype in subscriptions.items():
        rospy.Subscriber(topic, msg_class(mtype), lambda m, h=handles[topic]: h(to_dict(m)), queue_size=QUEUE_SIZE)
    for limb in ("left", "right"):
        name, stype = topics(limb)["ik"]
        srv = msg_class(stype, service=True)
        handler = baxter.services()[name]
        rospy.Service(name, srv, lambda req, h=handler, s=srv: from_dict(s._response_class, h(to_dict(req))))
    baxter.start()
    camera_topic, camera_type = t["camera"]
    print(READY_LINE, flush=True)
    rate = rospy.Rate(CAMERA_HZ)
    while not rospy.is_shutdown():
        publish(camera_topic, camera_type, baxter.camera_image("left"))
        rate.sleep()
    baxter.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
