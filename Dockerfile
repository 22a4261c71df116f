# The zenfdi package and its CLI. Every compose service runs `zenfdi <command>` from this image.
#   docker build -t zenfdi .
#   docker run --rm zenfdi simulate configs/paper-simulation.yaml --out /results/sim
FROM python:3.11-slim
ENV PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /app
COPY pyproject.toml README.md ./
COPY zenfdi ./zenfdi
COPY agents ./agents
COPY plant ./plant
COPY orchestrator ./orchestrator
COPY configs ./configs
RUN pip install ".[ros2]" && zenfdi --help > /dev/null
EXPOSE 7447
ENTRYPOINT ["zenfdi"]
CMD ["--help"]
