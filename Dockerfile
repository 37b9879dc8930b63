# The Encore server/worker image. `docker compose up` runs PostgreSQL, the server and scalable workers.
FROM python:3.11-slim-bookworm

# Headless MuJoCo rendering on the CPU (EGL through Mesa's llvmpipe), and what OpenCV links against.
RUN apt-get update \
 && apt-get install -y --no-install-recommends libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0 libgl1 libglib2.0-0 \
 && rm -rf /var/lib/apt/lists/*

WORKDIR /opt/encore
COPY pyproject.toml README.md ./
COPY server server
COPY sandbox sandbox
COPY worker worker
COPY web web
COPY migrations migrations
RUN pip install --no-cache-dir ".[sim,postgres]"

# Workers run unprivileged: in a container the jail keeps rlimits, Landlock and seccomp (see README).
RUN useradd --create-home --uid 10001 encore && mkdir /data && chown encore /data
USER encore
ENV ENCORE_DATA_DIR=/data ENCORE_HOST=0.0.0.0 MUJOCO_GL=egl
EXPOSE 8000
ENTRYPOINT ["encore"]
CMD ["serve"]
