// sitl/splits: see splits.hpp. The bounds come from splits.json through CMake.
#include "sitl/splits/splits.hpp"

namespace canopy::sitl::splits {
namespace {
constexpr uint64_t kValidationFirst = CANOPY_VALIDATION_FIRST_SEED;
constexpr uint64_t kTestFirst = CANOPY_TEST_FIRST_SEED;
static_assert(0 < kValidationFirst && kValidationFirst < kTestFirst, "splits.json: train < validation < test");
}  // namespace

uint64_t first_seed(Split s) {
  switch (s) {
    case Split::kTrain: return 0;
    case Split::kValidation: return kValidationFirst;
    case Split::kTest: return kTestFirst;
  }
  return 0;
}

std::optional<uint64_t> last_seed(Split s) {
  switch (s) {
    case Split::kTrain: return kValidationFirst - 1;
    case Split::kValidation: return kTestFirst - 1;
    case Split::kTest: return std::nullopt;
  }
  return std::nullopt;
}

Split split_of(uint64_t seed) {
  if (seed >= kTestFirst) return Split::kTest;
  if (seed >= kValidationFirst) return Split::kValidation;
  return Split::kTrain;
}

const char* name(Split s) {
  switch (s) {
    case Split::kTrain: return "train";
    case Split::kValidation: return "validation";
    case Split::kTest: return "test";
  }
  return "?";
}

std::string range_text(Split s) {
  const auto last = last_seed(s);
  return std::to_string(first_seed(s)) + (last ? "-" + std::to_string(*last) : std::string(" and up"));
}

std::optional<Split> common_split(const std::vector<uint64_t>& seeds, std::string& error) {
  if (seeds.empty()) {
    error = "no seeds";
    return std::nullopt;
  }
  const Split first = split_of(seeds.front());
  for (uint64_t s : seeds) {
    if (split_of(s) != first) {
      error = "seed " + std::to_string(seeds.front()) + " is a " + name(first) + " world (" + range_text(first) + "), seed " +
              std::to_string(s) + " a " + name(split_of(s)) + " world (" + range_text(split_of(s)) + ")";
      return std::nullopt;
    }
  }
  return first;
}

}  // namespace canopy::sitl::splits
