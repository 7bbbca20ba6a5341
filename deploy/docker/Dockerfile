# One image for every PegMARL process (`pegmarl discriminator|learner|actor|train ...`).
# Build from the repository root: docker build -f deploy/docker/Dockerfile -t pegmarl:dev .
FROM rust:1.95-bookworm AS build
WORKDIR /src
COPY . .
# protoc comes from the protoc-bin-vendored build dependency: nothing to install.
RUN cargo build --release --locked -p pegmarl && strip target/release/pegmarl

FROM debian:bookworm-slim
RUN useradd --system --uid 10001 --home /var/lib/pegmarl --shell /usr/sbin/nologin pegmarl \
    && install -d -o pegmarl -g pegmarl /var/lib/pegmarl
COPY --from=build /src/target/release/pegmarl /usr/local/bin/pegmarl
USER pegmarl
WORKDIR /var/lib/pegmarl
ENTRYPOINT ["/usr/local/bin/pegmarl"]
