"""Two UAVs on one machine: two dptracker nodes in their own namespaces, each with its own bag and camera."""
import cv2
import pytest

from node_harness import TARGET_BOX, NodeProcess, RosPeer, moving_block_frame

pytestmark = [pytest.mark.ros, pytest.mark.slow]   # two nodes with their bags: about 7 s


def test_two_namespaced_nodes_track_their_own_camera_into_their_own_bag(tiny_checkpoint, tmp_path):
    from rosbags.rosbag2 import Reader
    from sensor_msgs.msg import CompressedImage

    from dptracker_ros.bag_report import read_bag

    bags = {ns: tmp_path / f"bag{ns}" for ns in ("uav1", "uav2")}
    # uav2's camera is remapped; its compressed topic follows the remap, as image_transport names it.
    with NodeProcess(tmp_path / "uav1.log", ros_args=("-r", "__ns:=/uav1"), checkpoint=tiny_checkpoint,
                     image_qos="reliable", bag_path=bags["uav1"]) as uav1, \
         NodeProcess(tmp_path / "uav2.log", ros_args=("-r", "__ns:=/uav2", "-r", "image:=camera/image_raw"),
                     checkpoint=tiny_checkpoint, image_qos="reliable", subscribe_compressed=True,
                     bag_path=bags["uav2"]) as uav2:
        peers = {"uav1": RosPeer("peer1", namespace="/uav1"), "uav2": RosPeer("peer2", namespace="/uav2")}
        try:
            camera = peers["uav2"].node.create_publisher(CompressedImage, "/uav2/camera/image_raw/compressed", 5)
            peers["uav1"].wait_ready(uav1)
            peers["uav2"].spin_until(lambda: camera.get_subscription_count() > 0, 60,
                                     "uav2's subscription of /uav2/camera/image_raw/compressed", uav2)
            peers["uav2"].spin_until(peers["uav2"].init_client.service_is_ready, 60, "uav2's services", uav2)

            first = peers["uav1"].image_message(moving_block_frame(0))
            peers["uav1"].publish_and_wait_track(first, uav1)
            assert peers["uav1"].initialize(first.header, TARGET_BOX, uav1).track_id == 1

            _ok, jpeg = cv2.imencode(".jpg", moving_block_frame(0))
            compressed = CompressedImage(format="jpeg", data=jpeg.tobytes())
            compressed.header.stamp = peers["uav2"].stamp()
            track = peers["uav2"].publish_and_wait_track(compressed, uav2, publisher=camera)
            assert track.track_id == 0
            response = peers["uav2"].initialize(compressed.header, TARGET_BOX, uav2)
            assert response.success and response.track_id == 1, response.message
            assert "/uav2/camera/image_raw/compressed" in uav2.output()
        finally:
            for peer in peers.values():
                peer.close()
        assert uav1.stop() == 0 and uav2.stop() == 0

    for ns, bag in bags.items():
        with Reader(bag) as reader:
            assert {c.topic for c in reader.connections} == {
                f"/{ns}/dptracker/{name}" for name in ("track", "error", "target_direction", "target_offset", "markers")}
        assert len(read_bag(bag, track_topic=f"/{ns}/dptracker/track", error_topic=f"/{ns}/dptracker/error")
                   .stamps_ns) >= 1
