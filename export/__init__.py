"""Export a trained torch checkpoint to ONNX, with the metadata inference needs and a parity check."""
