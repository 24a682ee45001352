"""The HTTP service: FastAPI app running the exported ONNX model with onnxruntime (no torch)."""

# The header that carries the API key (service/auth.py checks it; clients such as ugp batch --server
# send it). Kept here, free of imports, so a client need not import FastAPI.
API_KEY_HEADER = "X-API-Key"
