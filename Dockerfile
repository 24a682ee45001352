# UGP registration service: onnxruntime on the CPU, no torch.
#
#   docker build -t ugp-service .          (needs ugp_core/assets/ugp_compact.onnx: `ugp export`, see docs/service.md)
#   docker run --rm -p 8000:8000 ugp-service
#
# Settings are UGP_* environment variables (docs/service.md), e.g. -e UGP_MAX_CONCURRENT_INFERENCES=2.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

WORKDIR /app

# Dependencies and code: only the `serve` extra (numpy, scipy, onnxruntime, fastapi, ...), never torch.
COPY pyproject.toml README.md constraints.txt ./
COPY ugp_core ./ugp_core
COPY service ./service
RUN pip install -c constraints.txt ".[serve]" && rm -rf build ./*.egg-info

# The exported model, produced by `ugp export` (not built here: the image has no torch).
COPY ugp_core/assets/ugp_compact.onnx /app/ugp_core/assets/ugp_compact.onnx
ENV UGP_MODEL_PATH=/app/ugp_core/assets/ugp_compact.onnx

RUN useradd --system --uid 10001 --no-create-home --shell /usr/sbin/nologin ugp
USER ugp

EXPOSE 8000

# No curl in slim images: urllib raises (exit 1) on a refused connection or a 503 from a failed model load.
HEALTHCHECK --interval=30s --timeout=5s --start-period=60s --retries=3 \
    CMD ["python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=4)"]

# Extra arguments go after the image name, e.g. `docker run ugp-service --workers 2`.
ENTRYPOINT ["ugp", "serve", "--host", "0.0.0.0", "--port", "8000"]
