# UGP registration service: onnxruntime on the CPU, no torch. The bundled model and the sample
# pair are package data, so `pip install .[serve]` puts them in the image.
#
#   docker build -t ugp-service .
#   docker run --rm -p 8000:8000 ugp-service
#   docker run --rm -p 8781:8781 -e UGP_PORT=8781 ugp-service      # another port
#
# Settings are UGP_* environment variables (docs/service.md), e.g. -e UGP_NUM_THREADS=2; extra
# `ugp serve` options go after the image name (`--workers 2`), all but --port: the port is
# UGP_PORT, which the HEALTHCHECK reads too. CI builds on a local stand-in for the base
# (`--build-arg BASE_IMAGE=...`, .ci/image_smoke); nothing else differs.
ARG BASE_IMAGE=python:3.11-slim

# Build stage: a venv with the `serve` extra at the versions of constraints.txt. Only /opt/ugp
# goes on; the sources, pip and its caches stay here.
FROM ${BASE_IMAGE} AS build
ENV PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_CONSTRAINT=/src/constraints.txt
WORKDIR /src
COPY constraints.txt pyproject.toml ./
# The dependencies first, in their own layer: a code change rebuilds only the layer below.
RUN python -m venv /opt/ugp \
    && /opt/ugp/bin/pip install -q --upgrade pip \
    && python -c "import tomllib; p = tomllib.load(open('pyproject.toml', 'rb'))['project']; \
print('\n'.join(p['dependencies'] + p['optional-dependencies']['serve']))" > serve.txt \
    && /opt/ugp/bin/pip install -q -r serve.txt
COPY README.md ./
COPY ugp_core ./ugp_core
COPY service ./service
# The service needs neither pip nor setuptools at run time.
RUN /opt/ugp/bin/pip install -q --no-deps . \
    && /opt/ugp/bin/pip uninstall -q -y pip setuptools

# Run stage: the base plus the venv, as an unprivileged user.
FROM ${BASE_IMAGE}
ENV PATH=/opt/ugp/bin:$PATH \
    PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    UGP_PORT=8000
COPY --from=build /opt/ugp /opt/ugp
RUN groupadd --gid 10001 ugp \
    && useradd --uid 10001 --gid 10001 --no-create-home --shell /usr/sbin/nologin ugp
# Numeric, so that an orchestrator's runAsNonRoot can verify it without reading /etc/passwd.
USER 10001:10001
EXPOSE 8000

# No curl in slim images: urllib raises (exit 1) on a refused connection or a 503 from a failed
# model load. The port is the entry point's: both read UGP_PORT.
HEALTHCHECK --interval=30s --timeout=5s --start-period=60s --retries=3 \
    CMD ["python", "-c", "import os, urllib.request; \
urllib.request.urlopen(f\"http://127.0.0.1:{os.environ['UGP_PORT']}/healthz\", timeout=4)"]

# exec: ugp is PID 1 and gets the SIGTERM of `docker stop`. A --port argument would move the
# server away from the port the HEALTHCHECK polls, so it is refused with the way to do it.
ENTRYPOINT ["/bin/sh", "-c", "for arg do case \"$arg\" in --p*) \
echo \"ugp-service: set the port with -e UGP_PORT=N (the HEALTHCHECK polls it), not $arg\" >&2; \
exit 2;; esac; done; exec ugp serve --host 0.0.0.0 --port \"$UGP_PORT\" \"$@\"", "ugp-service"]
