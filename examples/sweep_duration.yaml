# Example sweep spec for `excavator sweep examples/sweep_duration.yaml --out runs/sweep_duration`
# (docs/studies.md). The paper's two studies of section 3.1 on one grid: digging time (Figure 10: 5, 7.5
# and 10 s, here with points in between) against the three paths of Figure 11. 15 points.
mode: grid
parameters:
  duration: [5.0, 6.25, 7.5, 8.75, 10.0]   # s, end time of the dig
  profile: [deep, medium, shallow]         # digging.profiles.<name>
# Values applied at every point (any dotted config key), e.g. a coarser path for a quick look:
# fixed: {digging.sample_rate_hz: 200.0}
