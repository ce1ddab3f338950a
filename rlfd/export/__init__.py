"""Export: a trained actor as a controller FMU or an ONNX graph."""
