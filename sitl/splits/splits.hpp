// sitl/splits: which split a world seed belongs to. Train, validation and test worlds are
// disjoint seed ranges declared once, in sitl/splits/splits.json (read at build time; Python
// reads the same file, nn/train/splits.py): models and firmware are chosen on validation worlds,
// Table 1 is flown on test worlds, and no tool that trains or collects data takes a test seed.
// Pure functions, no I/O.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace canopy::sitl::splits {

enum class Split { kTrain, kValidation, kTest };

uint64_t first_seed(Split s);                       // the range's first seed
std::optional<uint64_t> last_seed(Split s);         // its last; nullopt: no end (test)
Split split_of(uint64_t seed);
const char* name(Split s);                          // "train", "validation", "test"
std::string range_text(Split s);                    // "0-499", "1000 and up"

// The one split all seeds belong to; nullopt (with `error` naming a seed of each split) when
// they span several, or when `seeds` is empty.
std::optional<Split> common_split(const std::vector<uint64_t>& seeds, std::string& error);

}  // namespace canopy::sitl::splits
