# The scaling rig (issue 9): N independent single-cylinder benches, each with its own valve, controller node
# and channels (valve01 ... valveNN), so the cost of the graph against the number of valves can be measured
# before and beside the quadruped. Every bench is the single_cylinder rig; each valve's sensors draw their own
# noise (seed offset = its index). N: --set bank.valves=N (default 12).
extends: single_cylinder
name: bench_bank
description: N independent single-cylinder benches (the graph's scaling rig, issue 9)
bank:
  valves: 12
