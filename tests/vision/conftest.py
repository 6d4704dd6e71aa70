"""Shared set-up of the vision tests: ultralytics stays offline (see yolo_detector.offline_env)."""
import os

os.environ.setdefault("YOLO_OFFLINE", "1")
