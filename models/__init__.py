"""The shipped detector (``yolov2_balls.onnx`` and its model card), installed as package
data of ``vlink.models``: :func:`vlink.assets.shipped` finds it from any folder."""
