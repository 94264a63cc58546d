# The Armature image used by docker-compose.yml (API and workers run the same image).
FROM python:3.11-slim

# pymeshlab needs OpenGL/GLib runtime libraries even headless; curl for debugging probes
RUN apt-get update \
 && apt-get install -y --no-install-recommends libgl1 libglib2.0-0 libgomp1 \
 && rm -rf /var/lib/apt/lists/*

ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 \
    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 \
    ARMATURE_DATA_DIR=/var/lib/armature

WORKDIR /srv/armature
COPY pyproject.toml README.md ./
COPY armature ./armature
COPY app ./app
COPY workers ./workers
COPY api_schemas ./api_schemas
RUN pip install --no-cache-dir . \
 && useradd --system --uid 10001 --home /var/lib/armature armature \
 && mkdir -p /var/lib/armature && chown armature /var/lib/armature

USER armature
EXPOSE 8000
CMD ["armature", "serve", "--host", "0.0.0.0", "--port", "8000"]
