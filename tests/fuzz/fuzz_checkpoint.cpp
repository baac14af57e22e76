// libFuzzer target: the checkpoint reader (harness/io/checkpoint.hpp parseCheckpoint).
// Expected outcomes: CheckpointData, or a CheckpointError. An accepted file must
// serialise back to exactly its own bytes (the format is canonical: any accepted
// input is a file this build could have written).
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <string_view>

#include "harness/io/checkpoint.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view bytes(reinterpret_cast<const char*>(data), size);
  perigrain::CheckpointData d;
  try {
    d = perigrain::parseCheckpoint(bytes, "<fuzz>");
  } catch (const perigrain::CheckpointError&) {
    return 0;
  }
  if (perigrain::serializeCheckpoint(d) != bytes) {
    std::fprintf(stderr, "accepted checkpoint does not serialise back to its bytes\n");
    std::abort();
  }
  return 0;
}
