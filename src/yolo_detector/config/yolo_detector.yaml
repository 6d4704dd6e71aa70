# Defaults of the yolo_detector node (ROS 2 params file); run it in the UAV namespace.
yolo_detector:
  ros__parameters:
    uav_id: uav0
    model_path: ""            # .pt or .onnx; "" = share/yolo_detector/models/person_yolov8n.pt
    backend: ultralytics      # ultralytics | onnxruntime (same boxes, onnxruntime needs no torch)
    confidence: 0.5           # detection threshold (0 to 1), the paper's 0.5
    iou: 0.5                  # NMS and cross-tile merge IoU (0 to 1)
    batch_size: 8             # tiles per forward pass (1 to 256)
    tile_size: 512            # [px] the paper's tiles
    min_overlap: 100          # [px] least overlap between neighbouring tiles
    inference_gsd_cm: 2.5     # [cm/px] finer images are downscaled to this first (0 = never); the recall
                              #   table (evaluate_detector --inference-gsd) must be measured with the same
    threads: 0                # CPU threads for inference, 0 = all cores
    queue_size: 2             # images waiting; beyond this the oldest is dropped and counted
    capture_wait: 1.0         # [s wall] wait for the capture message matching an image's stamp
    publish_debug_image: true # annotated image on detections/image (only while subscribed)
    stats_period: 10.0        # [s wall] between statistics log lines
