# Multi-stage build: the same system package as scripts/setup (Debian's OpenBLAS).
FROM rust:1-bookworm AS build
RUN apt-get update && apt-get install -y libopenblas-dev && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY . .
RUN cargo build --release --locked

FROM debian:bookworm-slim
RUN apt-get update && apt-get install -y libopenblas0-pthread && rm -rf /var/lib/apt/lists/* \
 && useradd --system --uid 10001 --home /data pdc
COPY --from=build /src/target/release/pdc-gains /usr/local/bin/pdc-gains
COPY fixtures /usr/share/pdc-gains/fixtures
USER pdc
WORKDIR /data
VOLUME ["/data"]
ENTRYPOINT ["pdc-gains"]
CMD ["synth", "/usr/share/pdc-gains/fixtures/paper-feasible/request.json"]
