"""ROS1 bags written with rosbags' own writer: RealSense layout, generic ROS, missing pieces, damage."""
from __future__ import annotations

import numpy as np
import pytest
from rosbags.rosbag1 import Writer
from rosbags.typesys import Stores, get_typestore

from depth_mocap.core.clip import RosbagClip, open_clip
from depth_mocap.core.clip import rosbag as rosbag_module
from depth_mocap.core.errors import CalibrationError, ClipFormatError

TS = get_typestore(Stores.ROS1_NOETIC)
Header = TS.types["std_msgs/msg/Header"]
Time = TS.types["builtin_interfaces/msg/Time"]
Image = TS.types["sensor_msgs/msg/Image"]
CameraInfo = TS.types["sensor_msgs/msg/CameraInfo"]
ROI = TS.types["sensor_msgs/msg/RegionOfInterest"]
Float32 = TS.types["std_msgs/msg/Float32"]

W, H = 48, 36
K = [40.0, 0.0, 23.5, 0.0, 41.0, 17.5, 0.0, 0.0, 1.0]
RS = "/device_0/sensor_0"
T0 = 1_700_000_000 * 10**9


def _header(t_ns, seq=0):
    return Header(seq=seq, stamp=Time(sec=t_ns // 10**9, nanosec=t_ns % 10**9), frame_id="depth")


def image(arr, encoding, t_ns=T0, bigendian=False, pad=0):
    arr = np.asarray(arr)
    h, w = arr.shape[:2]
    data = arr.astype(arr.dtype.newbyteorder(">" if bigendian else "<")).tobytes()
    row = len(data) // h
    if pad:
        data = b"".join(data[r * row:(r + 1) * row] + bytes(pad) for r in range(h))
    return Image(header=_header(t_ns), height=h, width=w, encoding=encoding, is_bigendian=int(bigendian),
                 step=row + pad, data=np.frombuffer(data, np.uint8))


def info(w=W, h=H, k=K, t_ns=T0):
    return CameraInfo(header=_header(t_ns), height=h, width=w, distortion_model="plumb_bob",
                      D=np.array([0.1, -0.2, 0.0, 0.0, 0.01]), K=np.array(k, float), R=np.eye(3).ravel(),
                      P=np.zeros(12), binning_x=0, binning_y=0,
                      roi=ROI(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))


def raw_frames(n, seed=0):
    rng = np.random.default_rng(seed)
    out = rng.integers(2000, 20000, size=(n, H, W)).astype(np.uint16)
    out[:, :2, :2] = 0
    return out


def write_bag(path, messages, chunk_threshold=None, lz4=False, abort=False):
    """messages: list of (topic, msgtype, t_ns, message)."""
    writer = Writer(path)
    if lz4:
        writer.set_compression(Writer.CompressionFormat.LZ4)
    if chunk_threshold:
        writer.chunk_threshold = chunk_threshold
    writer.open()
    conns = {}
    for topic, msgtype, t_ns, msg in messages:
        if topic not in conns:
            conns[topic] = writer.add_connection(topic, msgtype, typestore=TS)
        writer.write(conns[topic], t_ns, TS.serialize_ros1(msg, msgtype))
    if abort:
        writer.abort()
    else:
        writer.close()
    return path


def realsense_bag(path, frames, unit=0.0001, dt_ns=33_333_333, **kw):
    msgs = [(f"{RS}/Depth_0/info/camera_info", "sensor_msgs/msg/CameraInfo", T0, info()),
            (f"{RS}/option/Depth Units/value", "std_msgs/msg/Float32", T0, Float32(data=unit)),
            ("/device_0/sensor_1/option/Depth Units/value", "std_msgs/msg/Float32", T0, Float32(data=0.5))]
    for i, f in enumerate(frames):
        t = T0 + i * dt_ns
        msgs.append((f"{RS}/Depth_0/image/data", "sensor_msgs/msg/Image", t, image(f, "16UC1", t)))
        msgs.append(("/device_0/sensor_1/Infrared_1/image/data", "sensor_msgs/msg/Image", t,
                     image(np.zeros((H, W), np.uint8), "mono8", t)))
        msgs.append(("/device_0/sensor_1/Color_0/image/data", "sensor_msgs/msg/Image", t,
                     image(np.zeros((H, W, 3), np.uint8), "rgb8", t)))
    return write_bag(path, msgs, **kw)


# -- good bags ----------------------------------------------------------------------------
@pytest.mark.parametrize("lz4", [False, True])
def test_realsense_bag(tmp_path, lz4):
    frames = raw_frames(12)
    path = realsense_bag(tmp_path / "rs.bag", frames, chunk_threshold=20_000, lz4=lz4)
    with open_clip(path) as clip:
        assert isinstance(clip, RosbagClip) and len(clip) == 12
        assert clip.topic == f"{RS}/Depth_0/image/data" and clip.camera_info_topic == f"{RS}/Depth_0/info/camera_info"
        assert clip.format_name.startswith("RealSense .bag") and clip.encoding == "16UC1"
        assert clip.depth_unit_m == pytest.approx(0.0001)  # the sensor_0 option, not sensor_1's
        i = clip.intrinsics
        assert (i.width, i.height, i.fx, i.fy, i.cx, i.cy) == (W, H, 40.0, 41.0, 23.5, 17.5)
        assert clip.distortion == {"model": "plumb_bob", "D": [0.1, -0.2, 0.0, 0.0, 0.01]}
        np.testing.assert_allclose(clip.timestamps_s, np.arange(12) * 0.033333333, atol=1e-9)
        assert clip.fps == pytest.approx(30.0, rel=1e-6)
        for k in (11, 0, 5, 6, 2):  # several chunks, random order
            np.testing.assert_allclose(clip.depth_m(k), frames[k] * np.float32(0.0001), rtol=1e-6)


def test_generic_float_bag_with_nan_and_a_decoy_camera_info(tmp_path):
    depth = np.full((3, H, W), 1.5, np.float32)
    depth[0, :4, :4] = np.nan
    depth[1] = np.nan
    rgb_info = info(w=640, h=480, k=[500, 0, 320, 0, 500, 240, 0, 0, 1])
    msgs = [("/camera/rgb/camera_info", "sensor_msgs/msg/CameraInfo", T0, rgb_info),
            ("/camera/depth/camera_info", "sensor_msgs/msg/CameraInfo", T0, info())]
    msgs += [("/camera/depth/image", "sensor_msgs/msg/Image", T0 + i * 10**8, image(d, "32FC1"))
             for i, d in enumerate(depth)]
    clip = RosbagClip(write_bag(tmp_path / "g.bag", msgs))
    assert clip.format_name.startswith("ROS1 bag") and clip.depth_unit_m == 1.0 and clip.fps == pytest.approx(10.0)
    assert clip.camera_info_topic == "/camera/depth/camera_info"
    d0 = clip.depth_m(0)
    assert np.all(d0[:4, :4] == 0) and np.all(d0[4:] == 1.5)
    with pytest.raises(ClipFormatError, match="frame 1.*NaN"):
        clip.depth_m(1)
    clip.depth_m(2)


def test_big_endian_rows_with_padding_and_mm_default(tmp_path):
    frames = raw_frames(2)
    msgs = [("/cam/camera_info", "sensor_msgs/msg/CameraInfo", T0, info())]
    msgs += [("/cam/depth", "sensor_msgs/msg/Image", T0 + i * 33_333_333, image(f, "mono16", bigendian=True, pad=6))
             for i, f in enumerate(frames)]
    clip = RosbagClip(write_bag(tmp_path / "be.bag", msgs))
    assert clip.depth_unit_m == 0.001 and any("millimetres" in n for n in clip.notes)
    np.testing.assert_allclose(clip.depth_m(1), frames[1] * np.float32(0.001), rtol=1e-6)


def test_open_deserialises_only_a_few_messages(tmp_path, monkeypatch):
    path = realsense_bag(tmp_path / "rs.bag", raw_frames(30))
    calls = []
    store = rosbag_module._store()
    real = store.deserialize_ros1
    monkeypatch.setattr(store, "deserialize_ros1", lambda raw, t: calls.append(t) or real(raw, t))
    clip = RosbagClip(path)
    # first message of the 3 image topics, the camera info, the depth-unit option: not the 90 images
    assert len(calls) == 5, calls
    calls.clear()
    clip.depth_m(17)
    assert calls == ["sensor_msgs/msg/Image"]


def test_single_frame_assumes_30_fps(tmp_path):
    clip = RosbagClip(realsense_bag(tmp_path / "one.bag", raw_frames(1)))
    assert clip.fps == 30.0 and clip.fps_assumed


# -- choosing the topic -------------------------------------------------------------------
def test_ambiguous_depth_topics_need_topic_option(tmp_path):
    f = raw_frames(1)[0]
    msgs = [("/cam/camera_info", "sensor_msgs/msg/CameraInfo", T0, info()),
            ("/left/image", "sensor_msgs/msg/Image", T0, image(f, "16UC1")),
            ("/right/image", "sensor_msgs/msg/Image", T0, image(f, "16UC1"))]
    path = write_bag(tmp_path / "two.bag", msgs)
    with pytest.raises(ClipFormatError, match="several depth image topics.*topic="):
        RosbagClip(path)
    assert open_clip(path, topic="/right/image").topic == "/right/image"
    with pytest.raises(ClipFormatError, match="no image topic '/nope'"):
        RosbagClip(path, topic="/nope")


def test_depth_named_topic_preferred_and_aligned_dropped(tmp_path):
    f = raw_frames(1)[0]
    msgs = [("/camera/depth/camera_info", "sensor_msgs/msg/CameraInfo", T0, info()),
            ("/camera/aligned_depth_to_color/image_raw", "sensor_msgs/msg/Image", T0, image(f, "16UC1")),
            ("/camera/depth/image_rect_raw", "sensor_msgs/msg/Image", T0, image(f, "16UC1")),
            ("/camera/ir/image", "sensor_msgs/msg/Image", T0, image(f, "16UC1"))]
    assert RosbagClip(write_bag(tmp_path / "a.bag", msgs)).topic == "/camera/depth/image_rect_raw"


# -- missing pieces and damage ------------------------------------------------------------
def test_no_camera_info_is_a_calibration_error(tmp_path):
    msgs = [("/cam/depth", "sensor_msgs/msg/Image", T0, image(raw_frames(1)[0], "16UC1"))]
    with pytest.raises(CalibrationError, match=r"nocal.bag: no sensor_msgs/CameraInfo for the 48x36 depth topic "
                                               r"/cam/depth"):
        RosbagClip(write_bag(tmp_path / "nocal.bag", msgs))


def test_camera_info_of_another_size_or_uncalibrated(tmp_path):
    f = raw_frames(1)[0]
    msgs = [("/cam/camera_info", "sensor_msgs/msg/CameraInfo", T0, info(w=640, h=480)),
            ("/cam/depth", "sensor_msgs/msg/Image", T0, image(f, "16UC1"))]
    with pytest.raises(CalibrationError, match=r"camera info topics: /cam/camera_info \(640x480\)"):
        RosbagClip(write_bag(tmp_path / "size.bag", msgs))
    msgs = [("/cam/camera_info", "sensor_msgs/msg/CameraInfo", T0, info(k=[0.0] * 9)),
            ("/cam/depth", "sensor_msgs/msg/Image", T0, image(f, "16UC1"))]
    with pytest.raises(CalibrationError, match="zero focal lengths"):
        RosbagClip(write_bag(tmp_path / "zero.bag", msgs))
    msgs = [("/cam/camera_info", "sensor_msgs/msg/CameraInfo", T0, info(k=[4000.0, 0, 20, 0, 4000, 20, 0, 0, 1])),
            ("/cam/depth", "sensor_msgs/msg/Image", T0, image(f, "16UC1"))]
    with pytest.raises(CalibrationError, match="absurd"):
        RosbagClip(write_bag(tmp_path / "absurd.bag", msgs))


def test_bad_depth_unit_option(tmp_path):
    with pytest.raises(CalibrationError, match="Depth Units/value = 0.0 is not a plausible depth unit"):
        RosbagClip(realsense_bag(tmp_path / "u.bag", raw_frames(2), unit=0.0))


def test_no_image_topic(tmp_path):
    msgs = [("/cam/camera_info", "sensor_msgs/msg/CameraInfo", T0, info()),
            ("/chatter", "std_msgs/msg/Float32", T0, Float32(data=1.0))]
    with pytest.raises(ClipFormatError, match=r"no sensor_msgs/Image messages; topics: /cam/camera_info .*/chatter"):
        RosbagClip(write_bag(tmp_path / "noimg.bag", msgs))


def test_only_non_depth_images(tmp_path):
    msgs = [("/cam/camera_info", "sensor_msgs/msg/CameraInfo", T0, info()),
            ("/cam/image", "sensor_msgs/msg/Image", T0, image(np.zeros((H, W), np.uint8), "mono8"))]
    with pytest.raises(ClipFormatError, match=r"no depth image topic.*/cam/image \(mono8\)"):
        RosbagClip(write_bag(tmp_path / "mono8.bag", msgs))


def test_frame_size_change_fails_on_that_frame(tmp_path):
    frames = raw_frames(3)
    msgs = [("/cam/camera_info", "sensor_msgs/msg/CameraInfo", T0, info())]
    msgs += [("/cam/depth", "sensor_msgs/msg/Image", T0 + i * 33_333_333, image(f, "16UC1"))
             for i, f in enumerate(frames[:2])]
    wider = image(np.zeros((H, W + 2), np.uint16), "16UC1")
    msgs.append(("/cam/depth", "sensor_msgs/msg/Image", T0 + 2 * 33_333_333, wider))
    clip = RosbagClip(write_bag(tmp_path / "sz.bag", msgs))
    clip.depth_m(1)
    with pytest.raises(ClipFormatError, match="frame 2: frame is 50x36"):
        clip.depth_m(2)


def test_short_image_data(tmp_path):
    msg = image(raw_frames(1)[0], "16UC1")
    msg = Image(header=msg.header, height=H, width=W, encoding="16UC1", is_bigendian=0, step=W * 2,
                data=msg.data[: W * 2 * 10])
    msgs = [("/cam/camera_info", "sensor_msgs/msg/CameraInfo", T0, info()),
            ("/cam/depth", "sensor_msgs/msg/Image", T0, msg)]
    with pytest.raises(ClipFormatError, match="too few for 48x36"):
        RosbagClip(write_bag(tmp_path / "short.bag", msgs)).depth_m(0)


def test_truncated_and_unindexed_bags(tmp_path):
    data = realsense_bag(tmp_path / "rs.bag", raw_frames(10)).read_bytes()
    (tmp_path / "cut.bag").write_bytes(data[: len(data) // 2])
    with pytest.raises(ClipFormatError, match="cut.bag: cannot be read as a ROS1 bag.*reindex"):
        RosbagClip(tmp_path / "cut.bag")
    (tmp_path / "cut_index.bag").write_bytes(data[:-40])  # only the index at the end is damaged
    with pytest.raises(ClipFormatError, match="cut_index.bag"):
        RosbagClip(tmp_path / "cut_index.bag")
    realsense_bag(tmp_path / "aborted.bag", raw_frames(3), abort=True)  # recorder killed: no index
    with pytest.raises(ClipFormatError, match="aborted.bag.*not indexed"):
        open_clip(tmp_path / "aborted.bag")


def test_garbage_after_the_magic(tmp_path):
    rng = np.random.default_rng(0)
    path = tmp_path / "junk.bag"
    path.write_bytes(b"#ROSBAG V2.0\n" + rng.integers(0, 256, 10_000, dtype=np.uint8).tobytes())
    with pytest.raises(ClipFormatError, match="junk.bag"):
        open_clip(path)


def test_corrupt_message_record_fails_on_read_not_at_open(tmp_path):
    # ROS bags carry no checksums: damaged pixel bytes cannot be detected, a damaged record structure can
    frames = raw_frames(10)
    path = realsense_bag(tmp_path / "rs.bag", frames, chunk_threshold=20_000)
    clip = RosbagClip(path)
    _, chunk_pos, offset = clip._entries[clip.topic][7]
    record = clip._reader.chunks[chunk_pos].datapos + offset  # uncompressed chunk: file position of the record
    clip.close()
    data = bytearray(path.read_bytes())
    data[record:record + 4] = b"\xff\xff\xff\x7f"  # the record's header length
    path.write_bytes(bytes(data))
    clip = RosbagClip(path)
    for k in (0, 6, 8, 9):
        np.testing.assert_allclose(clip.depth_m(k), frames[k] * np.float32(0.0001), rtol=1e-6)
    with pytest.raises(ClipFormatError, match="rs.bag topic .* frame 7: message cannot be decoded"):
        clip.depth_m(7)
