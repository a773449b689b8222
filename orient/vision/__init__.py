"""Vision: the controller's only feedback (design/method.md, section Vision).

Zona ellipse (local standard deviation, robust least-squares ellipse fit), cytoplasm
segmentation and exclusion circle, polar body CNN run fully convolutionally over the
zona's region of interest, Lucas-Kanade tracking between frames, and the in-plane
orientation. Pixels live only in this package; `Estimate` also carries micrometres.
"""
