"""Offline detection for search teams: a folder of UAV photos -> GeoJSON and CSV of people.

Metadata read from each JPEG (nothing is assumed where it is missing):

- EXIF GPS latitude/longitude of the camera (required);
- DJI XMP ``drone-dji:RelativeAltitude`` (height above the take-off point, required),
  ``GimbalYawDegree`` (or ``FlightYawDegree``), ``GimbalPitchDegree`` (-90 = nadir) and
  ``GimbalRollDegree`` (yaw and pitch required);
- the field of view from EXIF ``FocalLengthIn35mmFilm`` (diagonal of the 36 x 24 mm
  frame), or from ``--camera`` (a preset of Table 3) when given.

Ground model: flat ground at the take-off point's height (the relative altitude is the
camera's height above it), i.e. the ray through each box centre is intersected with the
horizontal plane ``RelativeAltitude`` metres below the camera. This is stated in every
output row (``ground_model``). Images that lack any required item, cannot be read, or
whose box rays do not meet the ground are listed in the report and skipped; their people
are never given a guessed position.

Usage: ``detect_photos PHOTOS_DIR --out results/`` writes ``detections.geojson``,
``detections.csv`` and ``skipped.csv``.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import re
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sar_common.geodesy import GeoAnchor
from sar_common.presets import CameraSpec, camera_names, camera_spec

from yolo_detector.detector import DEFAULT_INFERENCE_GSD_CM, DetectorError, PersonDetector

JPEG_SUFFIXES = (".jpg", ".jpeg")
GROUND_MODEL = "flat_at_takeoff"
_XMP_KEYS = ("RelativeAltitude", "AbsoluteAltitude", "GimbalYawDegree", "GimbalPitchDegree",
             "GimbalRollDegree", "FlightYawDegree")


class MetadataError(ValueError):
    """A photo without the metadata needed to georeference it (the message says which)."""


@dataclass(frozen=True)
class PhotoPose:
    latitude: float
    longitude: float
    relative_altitude: float   # [m] above the take-off point
    yaw_deg: float             # compass, clockwise from north
    pitch_deg: float           # -90 = nadir
    roll_deg: float
    width: int
    height: int
    horizontal_fov: float      # [rad]
    vertical_fov: float        # [rad]
    camera: str


def _ratio(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError, ZeroDivisionError):
        num, den = v
        return float(num) / float(den)


def _dms(values, ref) -> float:
    d, m, s = (_ratio(x) for x in values)
    out = d + m / 60.0 + s / 3600.0
    return -out if str(ref).upper() in ("S", "W") else out


def read_xmp(raw: bytes) -> dict[str, float]:
    """DJI XMP values (attribute or element form) found in a file's bytes."""
    out = {}
    text = raw.decode("latin-1")
    for key in _XMP_KEYS:
        m = re.search(r'drone-dji:%s\s*=\s*"([^"]*)"' % key, text) or re.search(
            r"<drone-dji:%s>([^<]*)</drone-dji:%s>" % (key, key), text)
        if m:
            try:
                out[key] = float(m.group(1).strip())
            except ValueError:
                raise MetadataError(f"XMP {key} is not a number: {m.group(1)!r}") from None
    return out


def fov_from_35mm(f35: float, width: int, height: int) -> tuple[float, float]:
    """(horizontal, vertical) FOV [rad] from a 35 mm-equivalent focal length (diagonal match)."""
    if not (f35 > 0 and math.isfinite(f35)):
        raise MetadataError(f"FocalLengthIn35mmFilm must be positive, got {f35}")
    half_diag = math.atan(math.hypot(36.0, 24.0) / (2.0 * f35))
    d = math.hypot(width, height)
    t = math.tan(half_diag)
    return 2 * math.atan(t * width / d), 2 * math.atan(t * height / d)


def read_pose(path: Path, camera: CameraSpec | None = None) -> tuple[np.ndarray, PhotoPose]:
    """RGB image and its pose; MetadataError / OSError with a clear reason otherwise."""
    from PIL import ExifTags, Image, UnidentifiedImageError

    raw = path.read_bytes()
    if not raw:
        raise MetadataError("empty file")
    try:
        import io

        with Image.open(io.BytesIO(raw)) as im:
            im.load()
            if im.format != "JPEG":
                raise MetadataError(f"not a JPEG file (content is {im.format})")
            exif = im.getexif()
            rgb = np.asarray(im.convert("RGB"))
    except (UnidentifiedImageError, OSError, SyntaxError) as exc:
        raise MetadataError(f"cannot decode image: {exc}") from exc
    gps = exif.get_ifd(ExifTags.IFD.GPSInfo)
    if not gps or 2 not in gps or 4 not in gps:
        raise MetadataError("no EXIF GPS latitude/longitude")
    try:
        lat = _dms(gps[2], gps.get(1, "N"))
        lon = _dms(gps[4], gps.get(3, "E"))
    except (TypeError, ValueError, ZeroDivisionError) as exc:
        raise MetadataError(f"malformed EXIF GPS position: {exc}") from exc
    if not (-90 <= lat <= 90 and -180 <= lon <= 180) or (lat == 0 and lon == 0):
        raise MetadataError(f"EXIF GPS position ({lat}, {lon}) is not usable")
    xmp = read_xmp(raw)
    if "RelativeAltitude" not in xmp:
        raise MetadataError("no DJI XMP RelativeAltitude (height above take-off)")
    yaw = xmp.get("GimbalYawDegree", xmp.get("FlightYawDegree"))
    if yaw is None or "GimbalPitchDegree" not in xmp:
        raise MetadataError("no DJI XMP gimbal yaw/pitch")
    h_rel = xmp["RelativeAltitude"]
    if not (h_rel > 0.5 and math.isfinite(h_rel)):
        raise MetadataError(f"RelativeAltitude {h_rel} m is not a usable height above ground")
    height, width = rgb.shape[:2]
    if camera is not None:
        hfov, vfov, name = camera.horizontal_fov, camera.vertical_fov, camera.name
    else:
        exif_ifd = exif.get_ifd(ExifTags.IFD.Exif)
        f35 = exif_ifd.get(ExifTags.Base.FocalLengthIn35mmFilm)
        if not f35:
            raise MetadataError("no EXIF FocalLengthIn35mmFilm; pass --camera with the camera preset")
        hfov, vfov = fov_from_35mm(float(f35), width, height)
        name = str(exif.get(ExifTags.Base.Model, "unknown")).strip("\x00 ")
    pose = PhotoPose(lat, lon, float(h_rel), float(yaw), float(xmp["GimbalPitchDegree"]),
                     float(xmp.get("GimbalRollDegree", 0.0)), width, height, hfov, vfov, name)
    return rgb, pose


def optical_rotation(yaw_deg: float, pitch_deg: float, roll_deg: float = 0.0) -> np.ndarray:
    """ENU rotation of the optical frame of a gimbal (DJI angles: compass yaw, pitch -90 = nadir).

    At pitch -90 it equals ``sensing.nadir_optical_rotation(pi/2 - yaw)``: top of image
    along the yaw direction.
    """
    psi = math.pi / 2.0 - math.radians(yaw_deg)
    fwd = np.array([math.cos(psi), math.sin(psi), 0.0])
    right = np.array([math.sin(psi), -math.cos(psi), 0.0])
    down = np.array([0.0, 0.0, -1.0])
    th = -math.radians(pitch_deg)  # downward tilt
    z = math.cos(th) * fwd + math.sin(th) * down
    y = -math.sin(th) * fwd + math.cos(th) * down
    x = right
    r = math.radians(roll_deg)
    x, y = math.cos(r) * x + math.sin(r) * y, -math.sin(r) * x + math.cos(r) * y
    return np.column_stack((x, y, z))


def locate(boxes: np.ndarray, pose: PhotoPose) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lat/lon/alt (n, 3), ENU around the camera's ground point (n, 3), valid (n,)) on flat ground."""
    from coverage_tracker.sensing import camera_spec_from
    from coverage_tracker.camera_geometry import pixel_rays

    spec = camera_spec_from(pose.horizontal_fov, pose.vertical_fov, pose.width, pose.height)
    b = np.asarray(boxes, dtype=float).reshape(-1, 4)
    rot = optical_rotation(pose.yaw_deg, pose.pitch_deg, pose.roll_deg)
    d = pixel_rays((b[:, 0] + b[:, 2]) / 2, (b[:, 1] + b[:, 3]) / 2, spec, rot)
    valid = d[:, 2] < -1e-6
    t = np.where(valid, pose.relative_altitude / np.maximum(-d[:, 2], 1e-6), np.nan)
    enu = np.array([0.0, 0.0, pose.relative_altitude]) + t[:, None] * d
    enu[:, 2] = 0.0
    anchor = GeoAnchor(pose.latitude, pose.longitude, 0.0)
    lat, lon, alt = anchor.to_geodetic(enu[:, 0], enu[:, 1], enu[:, 2])
    lla = np.column_stack((np.atleast_1d(lat), np.atleast_1d(lon), np.atleast_1d(alt)))
    lla[~valid] = np.nan
    return lla, enu, valid


def run(photos: Path, out: Path, detector, camera: CameraSpec | None = None, progress: bool = True) -> dict:
    """Detect in every JPEG of ``photos``; writes the outputs and returns a summary."""
    from tqdm import tqdm

    files = sorted(p for p in Path(photos).iterdir() if p.is_file() and p.suffix.lower() in JPEG_SUFFIXES)
    others = sorted(p for p in Path(photos).iterdir() if p.is_file() and p.suffix.lower() not in JPEG_SUFFIXES)
    out.mkdir(parents=True, exist_ok=True)
    features, rows, skipped = [], [], [(p.name, "not a .jpg/.jpeg file") for p in others]
    for path in tqdm(files, desc="photos", unit="img", disable=not progress, file=sys.stderr):
        try:
            rgb, pose = read_pose(path, camera)
        except (MetadataError, OSError) as exc:
            skipped.append((path.name, str(exc)))
            continue
        gsd = 100.0 * 2 * pose.relative_altitude * math.tan(pose.horizontal_fov / 2) / pose.width
        det = detector.detect(rgb, gsd)  # the nadir GSD selects the inference scale
        lla, enu, valid = locate(det.boxes, pose)
        if len(det) and not valid.any():
            skipped.append((path.name, "camera looks above the horizon: no ground position"))
        for k in range(len(det)):
            if not valid[k]:
                continue
            props = {"image": path.name, "score": round(float(det.scores[k]), 4),
                     "class": det.class_name(det.classes[k]),
                     "box": [round(float(v), 1) for v in det.boxes[k]], "nadir_gsd_cm": round(gsd, 3),
                     "relative_altitude_m": pose.relative_altitude, "ground_model": GROUND_MODEL}
            features.append({"type": "Feature", "geometry": {"type": "Point", "coordinates":
                             [round(float(lla[k, 1]), 8), round(float(lla[k, 0]), 8)]}, "properties": props})
            rows.append([path.name, f"{lla[k, 0]:.8f}", f"{lla[k, 1]:.8f}", f"{det.scores[k]:.4f}",
                         *(f"{v:.1f}" for v in det.boxes[k]), f"{gsd:.3f}", GROUND_MODEL])
    (out / "detections.geojson").write_text(json.dumps({"type": "FeatureCollection", "features": features}, indent=1),
                                            encoding="utf-8")
    with open(out / "detections.csv", "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["image", "latitude", "longitude", "score", "x_min", "y_min", "x_max", "y_max",
                    "nadir_gsd_cm", "ground_model"])
        w.writerows(rows)
    with open(out / "skipped.csv", "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["image", "reason"])
        w.writerows(skipped)
    return {"images": len(files), "detections": len(rows), "skipped": skipped}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Detect people in a folder of UAV photos (EXIF GPS + DJI XMP).")
    ap.add_argument("photos", help="folder of JPEG photos")
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--model", help="model file (.pt / .onnx); default: the shipped model")
    ap.add_argument("--backend", default="ultralytics")
    ap.add_argument("--confidence", type=float, default=0.5)
    ap.add_argument("--iou", type=float, default=0.5)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--inference-gsd", type=float, default=DEFAULT_INFERENCE_GSD_CM,
                    help="photos finer than this GSD [cm/px] are downscaled to it before detection "
                         "(default: the node's, %(default)s; 0: never)")
    ap.add_argument("--camera", choices=camera_names(), help="camera preset for the FOV (else EXIF 35 mm focal length)")
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    if not Path(a.photos).is_dir():
        print(f"detect_photos: {a.photos} is not a folder", file=sys.stderr)
        return 2
    try:
        detector = PersonDetector(a.model, backend=a.backend, confidence=a.confidence, iou=a.iou, batch=a.batch,
                                  inference_gsd_cm=a.inference_gsd)
    except DetectorError as exc:
        print(f"detect_photos: {exc}", file=sys.stderr)
        return 2
    summary = run(Path(a.photos), Path(a.out), detector, camera_spec(a.camera) if a.camera else None,
                  progress=not a.no_progress)
    print(f"{summary['images']} photos, {summary['detections']} people located, {len(summary['skipped'])} skipped")
    for name, why in summary["skipped"]:
        print(f"  skipped {name}: {why}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
