# CPU image of ras_torchrl. Installs the project the way the README does (PyTorch 2.13.0 CPU
# build first, then the project with its dev extras) and runs the main job by default.
#   docker build -t ras_torchrl .
#   docker run --rm -v "$PWD/outputs:/app/outputs" ras_torchrl                      # main job
#   docker run --rm ras_torchrl python -m pytest                                    # tests
#   docker run --rm ras_torchrl python -m ras_torchrl stage=H env=harvester         # any Hydra call
FROM python:3.11-slim

ENV PIP_NO_CACHE_DIR=1 \
    PYTHONUNBUFFERED=1 \
    MPLBACKEND=Agg \
    WANDB_MODE=offline

WORKDIR /app
RUN pip install --upgrade pip \
 && pip install torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu

COPY pyproject.toml README.md ./
COPY envs ./envs
COPY ras_torchrl ./ras_torchrl
COPY conf ./conf
COPY tests ./tests
COPY benchmarks ./benchmarks
RUN pip install -e ".[dev]"

CMD ["python", "-m", "ras_torchrl", "stage=all", "env=double_integrator"]
