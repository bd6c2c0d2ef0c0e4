"""The detector's output strides, without torch (the ONNX runtime's metadata reads them)."""

#: the output stride of Darknet's YOLOv2 (the default of every model).
STRIDE = 32
#: output strides a backbone may have (number of stride-2 pools: 3, 4 or 5).
STRIDES = (8, 16, 32)
