# The delaylab image: the package with its scenarios and models, for `docker compose up`
# (robot, shim, cloud, zenoh router and Rerun web viewer all run from it).
FROM python:3.11-slim

ENV PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

WORKDIR /app
# The dependencies first, in a layer of their own: pyproject.toml's list at constraints.txt's versions.
# Editing the source then does not reinstall MuJoCo, numba and Rerun.
COPY pyproject.toml constraints.txt ./
RUN python -c "import tomllib; print('\n'.join(tomllib.load(open('pyproject.toml', 'rb'))['project']['dependencies']))" \
        > /tmp/requirements.txt \
    && pip install -r /tmp/requirements.txt -c constraints.txt \
    && rm /tmp/requirements.txt
# The package alone; `pip check` fails the build if pyproject.toml asks for what the layer above lacks.
COPY README.md ./
COPY delaylab ./delaylab
COPY robot_node ./robot_node
COPY cloud_node ./cloud_node
RUN pip install --no-deps . && pip check
COPY models ./models
COPY scenarios ./scenarios
# Containers run as an unprivileged user.  The folders compose mounts belong to it, so that the named volumes
# made from them (each node's keys) do too.
RUN useradd --create-home --uid 10001 delaylab \
    && mkdir -p /runs /keys/robot /keys/shim /keys/cloud && chown -R delaylab:delaylab /runs /keys
USER delaylab
# Compile the numba kernels at build, as that user: their cache (/home/delaylab/.cache/delaylab/numba, keyed by
# the kernels' source, not their path) is in the image, so containers start warm.  `delaylab warm` compiles what a scenario's
# lockstep run and its real-time processes call.  A host whose CPU differs from the build machine's compiles
# them again on first use.
RUN delaylab warm scenarios/paper.yaml

CMD ["delaylab", "run", "scenarios/paper.yaml", "--out", "/runs/lockstep"]
