# rivetplan: the planning service beside the cell controller.
#   docker build -t rivetplan .
#   docker run -p 8000:8000 -v rivetplan-data:/data rivetplan
# Settings: RIVETPLAN_* environment variables (app/README_service.md); plans live in /data.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    MPLBACKEND=Agg \
    RIVETPLAN_DATA_DIR=/data

WORKDIR /opt/rivetplan
COPY pyproject.toml README.md ./
COPY dynamics ./dynamics
COPY planner ./planner
COPY app ./app
COPY examples ./examples
RUN pip install -q . \
 && useradd --system --create-home --uid 10001 rivetplan \
 && mkdir -p /data \
 && chown rivetplan:rivetplan /data

USER rivetplan
VOLUME ["/data"]
EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=5s --start-period=30s --retries=3 \
  CMD ["python", "-c", "import sys, urllib.request; sys.exit(urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=4).status != 200)"]
CMD ["rivetplan", "serve", "--host", "0.0.0.0", "--port", "8000"]
