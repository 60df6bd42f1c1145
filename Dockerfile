# The sonorepro server and worker image (docker-compose.yml). Python 3.11, the package and its dependencies.
# Build the browser UI first (`make frontend`): the image serves frontend/dist at /.
FROM python:3.11-slim
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1
RUN apt-get update && apt-get install -y --no-install-recommends libgl1 libglib2.0-0 && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY pyproject.toml README.md ./
COPY backend backend
COPY hardware hardware
COPY migrations migrations
COPY frontend/dist frontend/dist
RUN pip install --no-cache-dir .
RUN useradd --system --uid 1000 sonorepro && mkdir /data && chown sonorepro /data
USER sonorepro
EXPOSE 8000
CMD ["sonorepro", "serve", "--host", "0.0.0.0", "--port", "8000"]
