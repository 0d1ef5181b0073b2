"""fetch_sim's camera as a ROS 2 image viewer on rmw_cyclonedds would see
it: Eclipse Cyclone DDS publishes a push goal (so the serving simulator
steps), then reads rt/camera/image_raw as sensor_msgs::msg::dds_::Image_
(fragmented samples of a few hundred kB) and rt/camera/camera_info as
sensor_msgs::msg::dds_::CameraInfo_, typed here from their upstream .msg
definitions. Prints one JSON summary line; exits 0 when at least COUNT
images and camera infos decoded.

Usage: cyclone_camera.py DOMAIN_ID COUNT [--timeout S]
"""

import json
import os
import sys
import time
from dataclasses import dataclass

sys.path.insert(0, os.path.dirname(__file__))
import cyclone_peer as peer  # noqa: E402  (sets CYCLONEDDS_URI for loopback)
from cyclonedds.core import Policy, Qos  # noqa: E402
from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.idl import IdlStruct  # noqa: E402
from cyclonedds.idl.types import array, float64, sequence, uint8, uint32  # noqa: E402
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402


@dataclass
class Image(IdlStruct, typename="sensor_msgs::msg::dds_::Image_"):
    header: peer.Header
    height: uint32
    width: uint32
    encoding: str
    is_bigendian: uint8
    step: uint32
    data: sequence[uint8]


@dataclass
class RegionOfInterest(IdlStruct, typename="sensor_msgs::msg::dds_::RegionOfInterest_"):
    x_offset: uint32
    y_offset: uint32
    height: uint32
    width: uint32
    do_rectify: bool


@dataclass
class CameraInfo(IdlStruct, typename="sensor_msgs::msg::dds_::CameraInfo_"):
    header: peer.Header
    height: uint32
    width: uint32
    distortion_model: str
    d: sequence[float64]
    k: array[float64, 9]
    r: array[float64, 9]
    p: array[float64, 12]
    binning_x: uint32
    binning_y: uint32
    roi: RegionOfInterest


def main():
    args = sys.argv[1:]
    timeout = 30.0
    if "--timeout" in args:
        i = args.index("--timeout")
        timeout = float(args[i + 1])
        del args[i : i + 2]
    domain, count = int(args[0]), int(args[1])
    dp = DomainParticipant(domain)
    reliable = Qos(Policy.Reliability.Reliable(1_000_000_000), Policy.History.KeepLast(2))
    latched = Qos(
        Policy.Reliability.Reliable(1_000_000_000),
        Policy.Durability.TransientLocal,
        Policy.History.KeepLast(1),
    )
    goals = DataWriter(dp, Topic(dp, "rt/pqm/goal", peer.Goal), qos=latched)
    images = DataReader(dp, Topic(dp, "rt/camera/image_raw", Image), qos=reliable)
    infos = DataReader(dp, Topic(dp, "rt/camera/camera_info", CameraInfo), qos=reliable)
    # Both readers matched before the goal, so the first frames the goal
    # brings find both of them (each topic is matched on its own).
    deadline = time.time() + timeout
    while time.time() < deadline and not all(
        r.get_subscription_matched_status().current_count > 0 for r in (images, infos)
    ):
        time.sleep(0.02)
    now = time.time()
    goals.write(peer.Goal(peer.Time(int(now), 0), "push", [1.3, 0.75, 0.42]))
    got_images, got_infos = [], []
    deadline = time.time() + timeout
    while time.time() < deadline and (len(got_images) < count or len(got_infos) < count):
        got_images += images.take(N=8)
        got_infos += infos.take(N=8)
        time.sleep(0.02)
    result = {
        "images": [
            {"width": m.width, "height": m.height, "encoding": m.encoding, "step": m.step,
             "bytes": len(m.data), "frame_id": m.header.frame_id,
             "stamp_ns": m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec,
             "distinct_values": len(set(m.data[:3000]))}
            for m in got_images
        ],
        "infos": [
            {"width": m.width, "height": m.height, "k": list(m.k), "p": list(m.p),
             "stamp_ns": m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec}
            for m in got_infos
        ],
    }
    ok = len(got_images) >= count and len(got_infos) >= count
    result["ok"] = ok
    print(json.dumps(result))
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
