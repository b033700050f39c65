#!/usr/bin/env bash
# Table and figures of the issue-4 grid, from the run directories only.
set -eu
cd "$(dirname "$0")/../.."
Q=".venv/bin/python -m qdot.cli"
$Q table results/grid/runs --out results/grid/table
$Q plot curves results/grid/runs --out results/grid/curves.png
$Q plot transport results/grid/runs/qdot/{hopper,walker2d,halfcheetah}-medium-replay-v5/default/s0 \
  --out results/grid/transport.png
$Q plot alpha results/alpha/runs results/grid/runs/qdot/hopper-medium-v5 --out results/alpha/alpha.png
