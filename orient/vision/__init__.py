"""Vision: the controller's only feedback (design/method.md, section Vision).

The orchestrator calls one thing::

    from orient.vision.pipeline import VisionPipeline
    pipe = VisionPipeline()                  # shipped CNN, threshold 0.33, tracking on
    est = pipe.estimate(frame_u8, um_per_px)  # -> Estimate (zona, cytoplasm, polar_body, orientation)
    pipe.reset()                             # a new oocyte / a jump: detect from scratch

Stages (each its own module), all at the working resolution WORK_UM_PER_PX = 0.72 um/px
(the rig's 1296x966 frame at 0.5x):
- zona.py: local std -> granular core -> rays to where the thresholded std ends (the zona's
  outer contour) -> robust least-squares ellipse (survives pipettes, dents, debris, vignetting);
- cytoplasm.py: threshold segmentation inside the zona, centroid, exclusion ellipse;
- detector.py: the CNN (conv, max-pool, 3 FC as convolutions) over the zona's box in one
  pass, coarse-to-fine, 5x5 Gaussian, maximum above 0.33 inside the zona ring and outside
  the exclusion region;
- tracking.py: pyramidal Lucas-Kanade between frames, forward-backward and CNN checked;
- orientation.py: angle about the zona centre, degrees (ccw from 3 o'clock) and o'clock;
- dataset.py / train.py / evaluate.py / metrics.py: training data from the camera
  emulator, training with the paper's balancing and mined hard negatives, Table I;
- imageio.py: PNG/TIFF (1-bit, CCITT)/JPEG to 8-bit grey with per-file errors.
Pixels live only in this package; Estimate also carries micrometres via um_per_px.
"""
