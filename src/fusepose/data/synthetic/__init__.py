"""The synthetic capture studio: procedural motion, a camera rig, 2D detections, IMUs, images."""
