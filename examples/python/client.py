#!/usr/bin/env python3
"""Example gRPC client of the PegMARL discriminator service (grpcio).

Generates the Python stubs from proto/ at run time (grpcio-tools, into a temporary directory),
waits for the service to report SERVING (bounded), then calls Info and ShapedReward and prints
the answers as JSON.

    python examples/python/client.py --addr 127.0.0.1:50051 [--token SECRET] [--ca cert.pem]

With --ca the channel is TLS, verified against that certificate (the service's own for a
self-signed one, `pegmarl tls self-signed`; service.tls in the run config).
"""
import argparse
import importlib
import json
import pathlib
import sys
import tempfile
import time

import grpc
from grpc_health.v1 import health_pb2, health_pb2_grpc
from grpc_tools import protoc

ROOT = pathlib.Path(__file__).resolve().parents[2]
PROTO_DIR = ROOT / "proto" / "proto"
PROTO = "pegmarl/discriminator/v1/discriminator.proto"
SERVICE = "pegmarl.discriminator.v1.DiscriminatorService"


def load_stubs(out_dir):
    """Compiles the service proto into out_dir and imports the generated modules."""
    include = pathlib.Path(protoc.__file__).parent / "_proto"
    rc = protoc.main([
        "grpc_tools.protoc",
        f"-I{PROTO_DIR}",
        f"-I{include}",
        f"--python_out={out_dir}",
        f"--grpc_python_out={out_dir}",
        PROTO,
    ])
    if rc != 0:
        sys.exit(f"protoc failed with status {rc}")
    sys.path.insert(0, str(out_dir))
    pb2 = importlib.import_module("pegmarl.discriminator.v1.discriminator_pb2")
    pb2_grpc = importlib.import_module("pegmarl.discriminator.v1.discriminator_pb2_grpc")
    return pb2, pb2_grpc


def wait_serving(channel, timeout_s):
    """Health-checks until SERVING or timeout_s; each try blocks until the channel is ready."""
    stub = health_pb2_grpc.HealthStub(channel)
    deadline = time.monotonic() + timeout_s
    last = None
    while time.monotonic() < deadline:
        remaining = max(0.1, deadline - time.monotonic())
        try:
            reply = stub.Check(
                health_pb2.HealthCheckRequest(service=SERVICE),
                timeout=remaining,
                wait_for_ready=True,
            )
            if reply.status == health_pb2.HealthCheckResponse.SERVING:
                return
            last = health_pb2.HealthCheckResponse.ServingStatus.Name(reply.status)
        except grpc.RpcError as e:
            last = f"{e.code().name}: {e.details()}"
    sys.exit(f"service not serving after {timeout_s}s (last answer: {last})")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--addr", required=True, help="host:port of the service")
    parser.add_argument("--token", help="bearer token, if the service requires one")
    parser.add_argument("--ca", help="PEM certificate(s) to verify a TLS service with")
    parser.add_argument("--wait-s", type=float, default=30.0, help="how long to wait for SERVING")
    args = parser.parse_args()

    with tempfile.TemporaryDirectory() as out:
        pb2, pb2_grpc = load_stubs(pathlib.Path(out))
        if args.ca:
            credentials = grpc.ssl_channel_credentials(
                root_certificates=pathlib.Path(args.ca).read_bytes())
            channel = grpc.secure_channel(args.addr, credentials)
        else:
            channel = grpc.insecure_channel(args.addr)
        with channel:
            wait_serving(channel, args.wait_s)
            stub = pb2_grpc.DiscriminatorServiceStub(channel)
            metadata = [("authorization", f"Bearer {args.token}")] if args.token else None

            info = stub.Info(pb2.InfoRequest(), metadata=metadata, timeout=10)
            agents = [
                {"agent": a.agent, "personal_dim": a.personal_dim,
                 "num_actions": a.num_actions, "demo_rows": a.demo_rows}
                for a in info.agents
            ]
            print(json.dumps({
                "info": {
                    "scenario": info.scenario,
                    "mode": pb2.Mode.Name(info.mode),
                    "reward_form": pb2.RewardForm.Name(info.reward_form),
                    "eta": info.eta,
                    "model_version": info.model_version,
                    "agents": agents,
                }
            }))

            # Agent 0 of lava-2 walking right along the top row from (0,0): the personal view is
            # (i/9, j/9); action 1 = right (j+1). The last row is a blocked move (s' = s).
            states, next_states, actions = [], [], []
            for j in range(4):
                states += [0.0, j / 9]
                next_states += [0.0, (j + 1) / 9]
                actions.append(1)
            states += [0.0, 4 / 9]
            next_states += [0.0, 4 / 9]
            actions.append(1)
            request = pb2.ShapedRewardRequest(
                batch=pb2.TransitionBatch(
                    agent=0, states=states, actions=actions, next_states=next_states),
                env_rewards=[0.0] * len(actions),
            )
            reply = stub.ShapedReward(request, metadata=metadata, timeout=10)
            if len(reply.shaped_rewards) != len(actions):
                sys.exit(f"expected {len(actions)} shaped rewards, got {len(reply.shaped_rewards)}")
            print(json.dumps({
                "shaped_reward": {
                    "model_version": reply.model_version,
                    "eta": reply.eta,
                    "shaped_rewards": list(reply.shaped_rewards),
                    "d_behavior": list(reply.d_behavior),
                    "d_transition": list(reply.d_transition),
                }
            }))


if __name__ == "__main__":
    main()
