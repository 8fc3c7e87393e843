// params: typed parameters declared as constexpr tables beside the code that owns them, a
// fixed-capacity store that validates every change, and CRC-checked persistence via hal::Storage.
// Never allocates (fixed arrays), never throws, never clamps: a bad value is refused with a reason.
// Not for ISRs. Strings passed in need not be NUL-terminated (std::string_view).
//
// Declaring (in the owning module's header, e.g. firmware/control/control.hpp):
//   inline constexpr canopy::params::ParamDef kRateParams[] = {
//     canopy::params::float_param("rate_roll_p", 0.15f, 0.0f, 1.0f, "", "roll rate P gain"),
//     canopy::params::int_param("loop_rate", 1000, 100, 8000, "Hz", "gyro loop rate"),
//   };
//   static_assert(canopy::params::check_group(kRateParams) == canopy::params::DefError::kNone);
//   std::span<const ParamDef> rate_params() { return kRateParams; }
// Wiring (app init): store.add_group(rate_params()); ... store.load(storage);
// Hot path: look a handle up once (handle("rate_roll_p", Type::kFloat)), then get_float(h).
//
// Declared once, bound to a settings struct (what the flight stages do): each entry names the
// member it fills, so the name is written in one place and read(store, table, settings) copies
// every value without a string lookup:
//   struct RateParams { float roll_p; };
//   inline constexpr auto kRateTable = canopy::params::table<RateParams>({
//     canopy::params::field(&RateParams::roll_p, "rate_roll_p", 0.15f, 0.0f, 2.0f, "", "roll P"),
//   });
//   store.add_group(kRateTable.defs);  ...  RateParams p; canopy::params::read(store, kRateTable, p);
//
// Storage image (little-endian): 16-byte header {u32 magic 'CNPY', u16 layout version, u16 count,
// u32 payload bytes, u32 CRC-32 (IEEE, over header bytes 0..11 then the payload)} followed by
// `count` 24-byte records {char name[16] (NUL padded), u8 type, u8 reserved[3], u32 value}.
// Records are matched by name, so adding or removing parameters keeps the others' values.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>
#include <string_view>

#include "firmware/base/base.hpp"
#include "firmware/hal/hal.hpp"

namespace canopy::params {

inline constexpr std::size_t kMaxNameLength = 16;   // characters
inline constexpr std::size_t kMaxParams = 128;
inline constexpr std::size_t kMaxGroups = 16;
inline constexpr std::size_t kValueTextSize = 32;   // enough for any value's text
inline constexpr std::size_t kMaxEnumValues = 16;
inline constexpr uint32_t kStorageMagic = 0x59504E43u;   // "CNPY" as little-endian bytes
inline constexpr uint16_t kLayoutVersion = 1;
inline constexpr std::size_t kHeaderBytes = 16;
inline constexpr std::size_t kRecordBytes = 24;
inline constexpr std::size_t kMaxReportedUnknown = 4;    // unknown stored names listed in a report

enum class Type : uint8_t { kInt32, kFloat, kBool, kEnum };
const char* to_string(Type t);

struct ParamDef {
  const char* name = nullptr;
  Type type = Type::kInt32;
  int32_t default_i = 0;   // int32, bool (0/1) and enum (index) parameters
  int32_t min_i = 0;
  int32_t max_i = 0;
  float default_f = 0.0f;  // float parameters
  float min_f = 0.0f;
  float max_f = 0.0f;
  const char* units = "";
  const char* description = "";
  std::span<const char* const> enum_names{};  // enum: value i is named enum_names[i]
};

constexpr ParamDef int_param(const char* name, int32_t def, int32_t min, int32_t max,
                             const char* units, const char* description) {
  ParamDef d;
  d.name = name;
  d.type = Type::kInt32;
  d.default_i = def;
  d.min_i = min;
  d.max_i = max;
  d.units = units;
  d.description = description;
  return d;
}
constexpr ParamDef float_param(const char* name, float def, float min, float max,
                               const char* units, const char* description) {
  ParamDef d;
  d.name = name;
  d.type = Type::kFloat;
  d.default_f = def;
  d.min_f = min;
  d.max_f = max;
  d.units = units;
  d.description = description;
  return d;
}
constexpr ParamDef bool_param(const char* name, bool def, const char* description) {
  ParamDef d;
  d.name = name;
  d.type = Type::kBool;
  d.default_i = def ? 1 : 0;
  d.min_i = 0;
  d.max_i = 1;
  d.description = description;
  return d;
}
constexpr ParamDef enum_param(const char* name, int32_t def, std::span<const char* const> names,
                              const char* description) {
  ParamDef d;
  d.name = name;
  d.type = Type::kEnum;
  d.default_i = def;
  d.min_i = 0;
  d.max_i = static_cast<int32_t>(names.size()) - 1;
  d.enum_names = names;
  d.description = description;
  return d;
}

// Definition checks, usable in static_assert beside the table.
enum class DefError : uint8_t {
  kNone,
  kBadName,         // null, empty, longer than kMaxNameLength, or not [a-z0-9_]
  kBadRange,        // min > max, or a non-finite bound
  kDefaultOutOfRange,
  kBadEnum,         // no names, too many, or a null name
  kDuplicateName,   // within the group
};
const char* to_string(DefError e);

constexpr bool name_char_ok(char c) {
  return (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_';
}
constexpr bool float_finite(float f) { return f == f && f <= 3.4028235e38f && f >= -3.4028235e38f; }
constexpr bool names_equal(const char* a, const char* b) {
  std::size_t i = 0;
  for (; i <= kMaxNameLength && a[i] != '\0' && b[i] != '\0'; ++i) {
    if (a[i] != b[i]) return false;
  }
  return i <= kMaxNameLength && a[i] == b[i];
}
constexpr DefError check_def(const ParamDef& d) {
  if (d.name == nullptr || d.name[0] == '\0') return DefError::kBadName;
  std::size_t n = 0;
  while (n <= kMaxNameLength && d.name[n] != '\0') {
    if (!name_char_ok(d.name[n])) return DefError::kBadName;
    ++n;
  }
  if (n > kMaxNameLength) return DefError::kBadName;
  if (d.type == Type::kFloat) {
    if (!float_finite(d.min_f) || !float_finite(d.max_f) || d.min_f > d.max_f) {
      return DefError::kBadRange;
    }
    if (!float_finite(d.default_f) || d.default_f < d.min_f || d.default_f > d.max_f) {
      return DefError::kDefaultOutOfRange;
    }
    return DefError::kNone;
  }
  if (d.type == Type::kEnum) {
    if (d.enum_names.empty() || d.enum_names.size() > kMaxEnumValues) return DefError::kBadEnum;
    for (const char* e : d.enum_names) {
      if (e == nullptr || e[0] == '\0') return DefError::kBadEnum;
    }
  }
  if (d.min_i > d.max_i) return DefError::kBadRange;
  if (d.default_i < d.min_i || d.default_i > d.max_i) return DefError::kDefaultOutOfRange;
  return DefError::kNone;
}
constexpr DefError check_group(std::span<const ParamDef> group) {
  for (std::size_t i = 0; i < group.size(); ++i) {
    const DefError e = check_def(group[i]);
    if (e != DefError::kNone) return e;
    for (std::size_t j = 0; j < i; ++j) {
      if (names_equal(group[i].name, group[j].name)) return DefError::kDuplicateName;
    }
  }
  return DefError::kNone;
}

// Runtime faults of get/set/parse and of add_group/save.
enum class Error : uint8_t {
  kUnknownName,
  kOutOfRange,
  kWrongType,
  kNotFinite,
  kParse,            // text is not a value of the parameter's type
  kTooManyParams,
  kTooManyGroups,
  kDuplicateName,    // across groups
  kBadDefinition,    // check_def failed (see last_def_error())
  kStorageTooSmall,
  kStorageIo,        // hal::Storage read/write returned false
};
const char* to_string(Error e);

enum class LoadStatus : uint8_t {
  kLoaded,           // image valid; values applied (see unknown/rejected counts)
  kEmpty,            // erased or never written: defaults
  kBadMagic,         // not a parameter image (corrupt): defaults
  kVersionMismatch,  // written by another layout version: defaults
  kBadHeader,        // header fields inconsistent (corrupt): defaults
  kTruncated,        // image extends past the end of storage: defaults
  kCrcMismatch,      // corrupt payload: defaults
  kReadError,        // storage read failed: defaults
};
const char* to_string(LoadStatus s);

struct LoadReport {
  LoadStatus status = LoadStatus::kEmpty;
  bool used_defaults = true;     // true for every status but kLoaded
  uint16_t stored_version = 0;   // from the header when one was read
  uint16_t applied = 0;          // records whose value was taken
  uint16_t unknown = 0;          // records naming no known parameter (skipped)
  uint16_t rejected = 0;         // known name but wrong type / out of range / not finite
  uint8_t unknown_listed = 0;
  std::array<std::array<char, kMaxNameLength + 1>, kMaxReportedUnknown> unknown_names{};
};

// Index of a parameter for hot-path reads (valid for the store that issued it).
struct Handle {
  uint16_t index = 0;
};

// CRC-32 (IEEE 802.3, reflected, init and final xor 0xFFFFFFFF). crc32("123456789") = 0xCBF43926.
uint32_t crc32_update(uint32_t state, std::span<const std::byte> data);  // state starts 0xFFFFFFFF
inline uint32_t crc32_final(uint32_t state) { return state ^ 0xFFFFFFFFu; }
uint32_t crc32(std::span<const std::byte> data);

class ParamStore {
 public:
  // Init: register a module's table. The table must outlive the store (static data). Validates
  // every definition and rejects a name already registered; on error nothing is added.
  Status<Error> add_group(std::span<const ParamDef> group);
  DefError last_def_error() const { return last_def_error_; }
  std::string_view last_failed_name() const { return failed_name_; }

  std::size_t size() const { return count_; }
  std::size_t group_count() const { return groups_; }
  // nullptr when unknown.
  const ParamDef* find(std::string_view name) const;
  Expected<std::size_t, Error> index_of(std::string_view name) const;
  const ParamDef& def(std::size_t index) const;

  // Index of a registered definition (by identity: the ParamDef add_group was given), no string
  // compares; size() when it was never registered.
  std::size_t index_of(const ParamDef* def) const;

  // Typed access by name. get/set of the wrong type -> kWrongType; set never clamps.
  Expected<int32_t, Error> get_int(std::string_view name) const;
  Expected<float, Error> get_float(std::string_view name) const;
  Expected<bool, Error> get_bool(std::string_view name) const;
  Expected<int32_t, Error> get_enum(std::string_view name) const;  // index into enum_names
  Status<Error> set_int(std::string_view name, int32_t v);
  Status<Error> set_float(std::string_view name, float v);
  Status<Error> set_bool(std::string_view name, bool v);
  Status<Error> set_enum(std::string_view name, int32_t index);

  // Hot path: resolve once, then read without string compares. Type must match.
  Expected<Handle, Error> handle(std::string_view name, Type type) const;
  int32_t get_int(Handle h) const;     // int32, bool, enum
  float get_float(Handle h) const;

  // Text, for the CLI. from_string accepts: int32 decimal (or 0x hex); float decimal/exponent;
  // bool 0/1/on/off/true/false (any case); enum value name (any case) or index.
  Status<Error> from_string(std::string_view name, std::string_view text);
  // Current value as text ("1000", "0.15", "ON", "ANGLE"); returns length (NUL-terminated).
  std::size_t to_string(std::size_t index, std::span<char> out) const;
  std::size_t default_to_string(std::size_t index, std::span<char> out) const;
  // "[100, 8000] Hz" / "ON, OFF" / "RATE, ANGLE, ..." ; returns length.
  std::size_t range_to_string(std::size_t index, std::span<char> out) const;
  // One-line reason for a refused set/from_string: "rate_roll_p: 9999 out of range [0, 1]".
  std::size_t explain(Error e, std::string_view name, std::string_view text,
                      std::span<char> out) const;

  void reset_to_defaults();
  bool is_default(std::size_t index) const;
  // Bumped on every successful change (set, load, defaults): owners re-read when it moves.
  uint32_t generation() const { return generation_; }

  // Persistence. save() writes the records, then the header (so an interrupted save fails the
  // CRC and loads as defaults). load() verifies the whole image before applying anything;
  // on any fault all parameters are defaults and the report says why.
  Status<Error> save(hal::Storage& storage) const;
  LoadReport load(hal::Storage& storage);
  std::size_t image_bytes() const { return kHeaderBytes + count_ * kRecordBytes; }

 private:
  struct Value {
    int32_t i = 0;
    float f = 0.0f;
  };
  Status<Error> check_value(const ParamDef& d, int32_t i, float f) const;
  void set_default(std::size_t index);

  const ParamDef* defs_[kMaxParams]{};
  Value values_[kMaxParams]{};
  std::size_t count_ = 0;
  std::size_t groups_ = 0;
  uint32_t generation_ = 0;
  DefError last_def_error_ = DefError::kNone;
  std::string_view failed_name_{};
};

// ---- declared once, bound to a settings struct -----------------------------------------------
// A parameter and the member of S it fills (exactly one member pointer is set, of the type
// that matches def.type: float, int32_t for int32 and enum (index), bool for bool).
template <class S>
struct Field {
  ParamDef def;
  float S::*f = nullptr;
  int32_t S::*i = nullptr;
  bool S::*b = nullptr;
};

template <class S>
constexpr Field<S> field(float S::*m, const char* name, float def, float min, float max,
                         const char* units, const char* description) {
  return Field<S>{float_param(name, def, min, max, units, description), m, nullptr, nullptr};
}
template <class S>
constexpr Field<S> field(int32_t S::*m, const char* name, int32_t def, int32_t min, int32_t max,
                         const char* units, const char* description) {
  return Field<S>{int_param(name, def, min, max, units, description), nullptr, m, nullptr};
}
template <class S>
constexpr Field<S> field(bool S::*m, const char* name, bool def, const char* description) {
  return Field<S>{bool_param(name, def, description), nullptr, nullptr, m};
}
// An enum parameter fills an int32_t member with the value's index into `names`.
template <class S>
constexpr Field<S> enum_field(int32_t S::*m, const char* name, int32_t def,
                              std::span<const char* const> names, const char* description) {
  return Field<S>{enum_param(name, def, names, description), nullptr, m, nullptr};
}

// A bound table: defs (what add_group registers; must be static storage) beside the members.
template <class S, std::size_t N>
struct Table {
  std::array<ParamDef, N> defs{};
  std::array<float S::*, N> f{};
  std::array<int32_t S::*, N> i{};
  std::array<bool S::*, N> b{};
};

template <class S, std::size_t N>
constexpr Table<S, N> table(const Field<S> (&fields)[N]) {
  Table<S, N> t;
  for (std::size_t k = 0; k < N; ++k) {
    t.defs[k] = fields[k].def;
    t.f[k] = fields[k].f;
    t.i[k] = fields[k].i;
    t.b[k] = fields[k].b;
  }
  return t;
}

// Every entry fills exactly one member, of its parameter's type; the definitions are valid.
template <class S, std::size_t N>
constexpr bool check_table(const Table<S, N>& t) {
  if (check_group(t.defs) != DefError::kNone) return false;
  for (std::size_t k = 0; k < N; ++k) {
    const int set = (t.f[k] != nullptr) + (t.i[k] != nullptr) + (t.b[k] != nullptr);
    if (set != 1) return false;
    switch (t.defs[k].type) {
      case Type::kFloat: if (t.f[k] == nullptr) return false; break;
      case Type::kInt32: case Type::kEnum: if (t.i[k] == nullptr) return false; break;
      case Type::kBool: if (t.b[k] == nullptr) return false; break;
    }
  }
  return true;
}

// Copies the table's current values into out. The table must have been registered with
// add_group (asserted). Cost: one identity search per entry.
template <class S, std::size_t N>
void read(const ParamStore& store, const Table<S, N>& t, S& out) {
  for (std::size_t k = 0; k < N; ++k) {
    const std::size_t index = store.index_of(&t.defs[k]);
    CANOPY_ASSERT(index < store.size());
    const Handle h{static_cast<uint16_t>(index)};
    if (t.f[k] != nullptr) {
      out.*(t.f[k]) = store.get_float(h);
    } else if (t.i[k] != nullptr) {
      out.*(t.i[k]) = store.get_int(h);
    } else {
      out.*(t.b[k]) = store.get_int(h) != 0;
    }
  }
}

}  // namespace canopy::params
