# rivetplan: the planning service beside the cell controller.
#   docker build -t rivetplan .
#   docker run -d -p 8000:8000 -v rivetplan-data:/data rivetplan
# Without Docker (Debian: apt-get install buildah, or podman), the same file:
#   buildah build -t rivetplan .    or    podman build -t rivetplan .
#   podman run -d -p 8000:8000 -v rivetplan-data:/data rivetplan
# Settings: RIVETPLAN_* environment variables (README.md, "Settings"); plans live in /data.
# Dependencies are pinned by constraints.txt (the README's install uses it too) and installed
# in their own layer, before the sources: a change to the code reinstalls nothing.
ARG PYTHON_IMAGE=docker.io/library/python:3.11.7-slim-bookworm
FROM ${PYTHON_IMAGE}

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    MPLBACKEND=Agg \
    RIVETPLAN_DATA_DIR=/data \
    RIVETPLAN_HOST=0.0.0.0 \
    RIVETPLAN_PORT=8000 \
    RIVETPLAN_SOLVER_DIR=/opt/rivetplan/solvers

WORKDIR /opt/rivetplan

# 1. the dependencies (run time, and psycopg for PostgreSQL), from pyproject.toml alone
COPY pyproject.toml constraints.txt ./
RUN python -c "import tomllib; p = tomllib.load(open('pyproject.toml', 'rb'))['project']; \
print('\n'.join(p['dependencies'] + p['optional-dependencies']['postgres']))" > /tmp/requirements.txt \
 && pip install -q -r /tmp/requirements.txt -c constraints.txt \
 && rm /tmp/requirements.txt

# 2. the sources, without touching the dependencies
COPY README.md ./
COPY rivetplan ./rivetplan
COPY dynamics ./dynamics
COPY planner ./planner
COPY app ./app
COPY examples ./examples
# 3. the OCP's NLPs compiled to machine code (planner/motion/compiled.py): gcc for this step
#    only, removed in the same layer; a plan loads them from RIVETPLAN_SOLVER_DIR
RUN pip install -q --no-deps . \
 && apt-get update -qq \
 && apt-get install -y -qq --no-install-recommends gcc libc6-dev >/dev/null \
 && rivetplan solvers compile --dir /opt/rivetplan/solvers \
 && apt-get purge -y -qq gcc libc6-dev >/dev/null && apt-get autoremove -y -qq >/dev/null \
 && rm -rf /var/lib/apt/lists/* \
 && groupadd --system --gid 10001 rivetplan \
 && useradd --system --uid 10001 --gid 10001 --home-dir /data --no-create-home rivetplan \
 && mkdir -p /data \
 && chown 10001:10001 /data

USER 10001:10001
VOLUME ["/data"]
EXPOSE 8000
# ready (map loaded, workers up) on the port the server listens on: RIVETPLAN_PORT
HEALTHCHECK --interval=30s --timeout=5s --start-period=60s --retries=3 \
  CMD ["python", "-c", "import os, sys, urllib.request; port = os.environ.get('RIVETPLAN_PORT') or '8000'; sys.exit(urllib.request.urlopen(f'http://127.0.0.1:{port}/readyz', timeout=4).status != 200)"]
CMD ["rivetplan", "serve"]
