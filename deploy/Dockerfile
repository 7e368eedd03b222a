# One image for every dlo service; deploy/compose.yaml picks the command.
#   docker build -f deploy/Dockerfile -t dlo:latest .
FROM python:3.11-slim

ENV PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /app

COPY pyproject.toml README.md* ./
COPY schemas ./schemas
COPY services ./services
COPY deploy ./deploy
RUN pip install .

RUN useradd --create-home dlo && mkdir -p /data/recordings && chown dlo /data/recordings
USER dlo
VOLUME /data/recordings
EXPOSE 7447
CMD ["dlo", "--help"]
