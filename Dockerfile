# CPU image of ras_torchrl. Installs the project the way `make` does (PyTorch 2.13.0 CPU build
# first, then the project with its dev extras) and runs the main job by default. It holds the
# whole checkout (less what .dockerignore leaves out), so the tests, the docs' code blocks and the
# examples run in it as in `.ci/run`:
#   docker build -t ras_torchrl .
#   docker run --rm -v "$PWD/outputs:/app/outputs" ras_torchrl                      # main job
#   docker run --rm ras_torchrl python -m pytest                                    # tests
#   docker run --rm ras_torchrl python -m ras_torchrl stage=H env=harvester         # any Hydra call
FROM python:3.11-slim

ENV PIP_NO_CACHE_DIR=1 \
    PYTHONUNBUFFERED=1 \
    MPLBACKEND=Agg

WORKDIR /app
RUN pip install --upgrade pip setuptools \
 && pip install torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu

COPY . .
RUN pip install -e ".[dev]"

CMD ["python", "-m", "ras_torchrl", "stage=all", "env=double_integrator"]
