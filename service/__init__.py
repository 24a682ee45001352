"""The HTTP service: FastAPI app running the exported ONNX model with onnxruntime (no torch)."""
