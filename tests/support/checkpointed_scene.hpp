// The small scene of the end-to-end restart and fault tests: 32 x 32 nodes to
// full failure in a few thousand steps (about 2 s on one thread), a checkpoint
// every 300 steps and 4 intermediate snapshots.
#pragma once
#include <string>

namespace perigrain_test {

inline const std::string kCheckpointedScene = R"toml([sample]
width = 4.0
height = 4.0
nodes_per_diameter = 8
notch_length = 0.8
[sample.grains]
phi = 0.5
[materials]
psi = 0.25
[output]
snapshots = 4
checkpoint_every = 300
)toml";

}  // namespace perigrain_test
