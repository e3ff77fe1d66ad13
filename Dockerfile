# One image for every team-mode process: `rolecast router | world | robot`.
#   docker build -t rolecast .                       (the runtime: no plotting, no recording)
#   docker build --build-arg EXTRAS=record -t rolecast-viewer .      (rerun, for the viewer)
#   docker build --build-arg BASE=rolecast-base:bookworm -t rolecast .
# BASE is any image with Python 3.11 and its venv module: python:3.11-slim from Docker Hub, or,
# with no registry at hand, the Debian image scripts/docker-base.sh builds from Debian's
# packages. `rolecast compose SCENARIO` writes a compose file that builds it once.
ARG BASE=python:3.11-slim
FROM ${BASE}

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PATH=/opt/venv/bin:$PATH

WORKDIR /app
# EXTRAS names optional dependencies of the package, e.g. "record" (rerun-sdk) for the viewer.
ARG EXTRAS=""
# The dependencies first, from pyproject.toml alone: a change to the sources rebuilds only the
# last layer.
COPY pyproject.toml ./
RUN python3 -m venv /opt/venv \
    && if [ -f /etc/ssl/certs/ca-certificates.crt ]; then \
         export PIP_CERT=/etc/ssl/certs/ca-certificates.crt; fi \
    && python3 -c 'import subprocess, sys, tomllib; \
p = tomllib.load(open("pyproject.toml", "rb"))["project"]; \
extra = [d for e in sys.argv[1].split(",") if e for d in p["optional-dependencies"][e]]; \
subprocess.check_call([sys.executable, "-m", "pip", "install", "--no-compile", *p["dependencies"], *extra])' \
       "$EXTRAS" \
    && rm -rf /root/.cache
COPY README.md ./
COPY wire ./wire
COPY netem ./netem
COPY agent ./agent
COPY world ./world
COPY scenarios ./scenarios
COPY rolecast ./rolecast
RUN if [ -f /etc/ssl/certs/ca-certificates.crt ]; then \
         export PIP_CERT=/etc/ssl/certs/ca-certificates.crt; fi \
    && pip install --no-compile --no-deps . \
    && find /opt/venv -name '__pycache__' -prune -exec rm -rf {} + \
    && rm -rf /root/.cache \
    && if command -v rerun >/dev/null; then rerun analytics disable >/dev/null; fi
# (rerun's viewer sends usage analytics unless told not to: the team talks to itself only.)

# Processes talk over Zenoh; a router listens on 7447, the rerun web viewer on 9090.
EXPOSE 7447
ENTRYPOINT ["rolecast"]
CMD ["--help"]
