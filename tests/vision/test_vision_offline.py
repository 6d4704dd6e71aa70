"""Offline photo detection: real EXIF GPS + DJI XMP JPEGs; unusable photos are reported and skipped."""
import csv
import json
import math

import numpy as np
import pytest
from PIL import Image

from coverage_tracker.sensing import camera_spec_from, nadir_optical_rotation
from sar_common.geodesy import GeoAnchor
from sar_common.grid import GridSpec
from sim_uav.camera_render import Person, render_image
from yolo_detector.offline import (
    MetadataError, fov_from_35mm, locate, optical_rotation, read_pose, read_xmp, run,
)

LAT, LON = 45.2368, 14.2031


def _dms(value):
    value = abs(value)
    d = int(value)
    m = int((value - d) * 60)
    s = (value - d - m / 60) * 3600
    return (float(d), float(m), round(s, 6))


def write_dji_jpeg(path, rgb, lat, lon, rel_alt, yaw=0.0, pitch=-90.0, roll=0.0, f35=24.0, xmp=True, gps=True):
    im = Image.fromarray(rgb)
    exif = Image.Exif()
    exif[0x0110] = "FC6310"  # Model
    if gps:
        exif[0x8825] = {1: "N" if lat >= 0 else "S", 2: _dms(lat), 3: "E" if lon >= 0 else "W", 4: _dms(lon),
                        5: 0, 6: 1180.0 + rel_alt}
    exif_ifd = exif.get_ifd(0x8769)
    exif_ifd[0xA405] = int(f35)  # FocalLengthIn35mmFilm
    kw = {"exif": exif.tobytes(), "quality": 95}
    if xmp:
        kw["xmp"] = (
            '<x:xmpmeta xmlns:x="adobe:ns:meta/"><rdf:RDF xmlns:rdf="http://www.w3.org/1999/02/22-rdf-syntax-ns#">'
            '<rdf:Description xmlns:drone-dji="http://www.dji.com/drone-dji/1.0/" '
            f'drone-dji:RelativeAltitude="+{rel_alt:.2f}" drone-dji:AbsoluteAltitude="+{1180 + rel_alt:.2f}" '
            f'drone-dji:GimbalYawDegree="{yaw:+.2f}" drone-dji:GimbalPitchDegree="{pitch:+.2f}" '
            f'drone-dji:GimbalRollDegree="{roll:+.2f}" drone-dji:FlightYawDegree="{yaw:+.2f}"/>'
            "</rdf:RDF></x:xmpmeta>"
        ).encode()
    im.save(path, "JPEG", **kw)


def test_metadata_round_trip(tmp_path):
    rgb = np.full((300, 400, 3), 120, np.uint8)
    write_dji_jpeg(tmp_path / "a.jpg", rgb, -LAT, -LON, 42.5, yaw=30.0, f35=28)
    img, pose = read_pose(tmp_path / "a.jpg")
    assert img.shape == (300, 400, 3)
    assert pose.latitude == pytest.approx(-LAT, abs=1e-7) and pose.longitude == pytest.approx(-LON, abs=1e-7)
    assert pose.relative_altitude == 42.5 and pose.yaw_deg == 30.0 and pose.pitch_deg == -90.0
    h, v = fov_from_35mm(28, 400, 300)
    assert pose.horizontal_fov == pytest.approx(h) and pose.vertical_fov == pytest.approx(v)
    # 28 mm equivalent: diagonal FOV 2 atan(21.63 / 28) = 75.4 deg
    assert math.degrees(2 * math.atan(math.tan(h / 2) * 500 / 400)) == pytest.approx(75.38, abs=0.05)
    assert read_xmp(b'<drone-dji:RelativeAltitude>12.5</drone-dji:RelativeAltitude>') == {"RelativeAltitude": 12.5}


def test_gimbal_rotation_matches_nadir_convention():
    for yaw_deg in (0.0, 37.0, -120.0):
        np.testing.assert_allclose(optical_rotation(yaw_deg, -90.0),
                                   nadir_optical_rotation(math.pi / 2 - math.radians(yaw_deg)), atol=1e-12)
    r = optical_rotation(10.0, -60.0, 3.0)
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)


def test_locate_flat_ground_exact(tmp_path):
    # A pixel's ray, intersected with the ground 50 m below, gives the point that projects there.
    write_dji_jpeg(tmp_path / "b.jpg", np.zeros((200, 300, 3), np.uint8), LAT, LON, 50.0, yaw=45.0)
    _, pose = read_pose(tmp_path / "b.jpg")
    lla, enu, ok = locate(np.array([[140.0, 20.0, 160.0, 40.0], [0.0, 0.0, 300.0, 200.0]]), pose)
    assert ok.all()
    spec = camera_spec_from(pose.horizontal_fov, pose.vertical_fov, 300, 200)
    from coverage_tracker.camera_geometry import project_points

    u, v, _ = project_points(enu + [0, 0, 0], [0, 0, 50.0], optical_rotation(45.0, -90.0), spec)
    np.testing.assert_allclose(u, [150.0, 150.0], atol=1e-6)
    np.testing.assert_allclose(v, [30.0, 100.0], atol=1e-6)
    # Top of the image is along the compass yaw (45 deg = north-east): point is NE of the camera.
    assert enu[0, 0] > 0 and enu[0, 1] > 0 and enu[0, 0] == pytest.approx(enu[0, 1], rel=1e-6)
    back = np.array(GeoAnchor(LAT, LON, 0.0).to_enu(lla[:, 0], lla[:, 1], lla[:, 2])).T
    np.testing.assert_allclose(back[:, :2], enu[:, :2], atol=1e-3)


def test_unusable_photos_are_reported_and_skipped(tmp_path):
    from yolo_detector.detector import PersonDetector

    d = tmp_path / "photos"
    d.mkdir()
    rgb = np.full((120, 160, 3), 90, np.uint8)
    (d / "empty.jpg").write_bytes(b"")
    (d / "corrupt.jpg").write_bytes(b"\xff\xd8\xff\xe0 this is not really a jpeg")
    Image.fromarray(rgb).save(d / "png_named.jpg", "PNG")
    write_dji_jpeg(d / "no_xmp.jpg", rgb, LAT, LON, 50.0, xmp=False)
    write_dji_jpeg(d / "no_gps.jpg", rgb, LAT, LON, 50.0, gps=False)
    (d / "notes.txt").write_text("flight notes")
    for name, why in (("empty.jpg", "empty"), ("corrupt.jpg", "cannot decode"), ("png_named.jpg", "not a JPEG"),
                      ("no_xmp.jpg", "RelativeAltitude"), ("no_gps.jpg", "GPS")):
        with pytest.raises(MetadataError, match=why):
            read_pose(d / name)
    det = PersonDetector(backend="onnxruntime")
    summary = run(d, tmp_path / "out", det, progress=False)
    reasons = dict(summary["skipped"])
    assert set(reasons) == {"empty.jpg", "corrupt.jpg", "png_named.jpg", "no_xmp.jpg", "no_gps.jpg", "notes.txt"}
    assert summary["detections"] == 0
    with open(tmp_path / "out" / "skipped.csv") as f:
        assert len(list(csv.DictReader(f))) == 6


def test_people_found_and_located(tmp_path):
    """Rendered nadir photos with people at known places: detections land on them."""
    from yolo_detector.detector import PersonDetector

    grid = GridSpec(-40.0, -40.0, 1.0, 80, 80)
    z = np.zeros(grid.shape)
    f35 = 24.0
    w, h = 1024, 768
    hfov, vfov = fov_from_35mm(f35, w, h)
    spec = camera_spec_from(hfov, vfov, w, h)
    anchor = GeoAnchor(LAT, LON, 0.0)
    d = tmp_path / "photos"
    d.mkdir()
    truth = []
    rng = np.random.default_rng(4)
    for k, (rel_alt, yaw_deg) in enumerate(((25.0, 0.0), (35.0, 70.0))):
        people = [Person(x=float(x), y=float(y), heading=float(rng.uniform(-3, 3)), clothing=int(c), trousers=5)
                  for (x, y), c in zip(rng.uniform(-8, 8, (4, 2)), (0, 3, 2, 1))]
        r = render_image(grid, z, (0.0, 0.0, rel_alt), spec,
                         yaw=math.pi / 2 - math.radians(yaw_deg), people=people, seed=k, sensor_noise=2.0)
        write_dji_jpeg(d / f"img{k}.jpg", r.image, LAT, LON, rel_alt, yaw=yaw_deg, f35=f35)
        truth += [(f"img{k}.jpg", p.position) for p in r.people if p.labelled]
    det = PersonDetector(backend="onnxruntime", confidence=0.3)  # this test is about locating, not recall
    summary = run(d, tmp_path / "out", det, progress=False)
    assert summary["skipped"] == []
    gj = json.loads((tmp_path / "out" / "detections.geojson").read_text())
    found = 0
    for name, pos in truth:
        lat, lon, _ = anchor.to_geodetic(pos[0], pos[1], 0.0)
        dists = [math.dist(anchor.to_enu(f["geometry"]["coordinates"][1], f["geometry"]["coordinates"][0], 0.0)[:2],
                           pos[:2]) for f in gj["features"] if f["properties"]["image"] == name]
        if dists and min(dists) < 0.5:
            found += 1
    assert found >= 0.75 * len(truth), (found, len(truth))
    with open(tmp_path / "out" / "detections.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(gj["features"]) and all(r["ground_model"] == "flat_at_takeoff" for r in rows)
