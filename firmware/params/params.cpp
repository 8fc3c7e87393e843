#include "firmware/params/params.hpp"

#include <bit>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>

namespace canopy::params {
namespace {

constexpr uint32_t kCrcPoly = 0xEDB88320u;   // reflected 0x04C11DB7
constexpr uint32_t kCrcInit = 0xFFFFFFFFu;
constexpr uint32_t kErasedWord = 0xFFFFFFFFu;
constexpr std::size_t kHeaderCrcCovered = 12;  // header bytes before the CRC field
constexpr int kHexBase = 16;
constexpr int kDecimalBase = 10;

// snprintf into a span: returns the length written (output always NUL-terminated).
template <typename... Args>
std::size_t fmt(std::span<char> out, const char* f, Args... args) {
  if (out.empty()) return 0;
  const int n = std::snprintf(out.data(), out.size(), f, args...);
  if (n < 0) {
    out[0] = '\0';
    return 0;
  }
  const auto len = static_cast<std::size_t>(n);
  return len < out.size() ? len : out.size() - 1;
}

// Append to a partially filled buffer.
template <typename... Args>
std::size_t append(std::span<char> out, std::size_t used, const char* f, Args... args) {
  if (used >= out.size()) return used;
  return used + fmt(out.subspan(used), f, args...);
}

char lower(char c) { return (c >= 'A' && c <= 'Z') ? static_cast<char>(c - 'A' + 'a') : c; }

bool iequals(std::string_view a, std::string_view b) {
  if (a.size() != b.size()) return false;
  for (std::size_t i = 0; i < a.size(); ++i) {
    if (lower(a[i]) != lower(b[i])) return false;
  }
  return true;
}

std::string_view trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t')) s.remove_suffix(1);
  return s;
}

// Copies text into a NUL-terminated buffer for strtol/strtof; false if it does not fit.
bool to_cstr(std::string_view text, std::array<char, kValueTextSize>& buf) {
  if (text.size() >= buf.size()) return false;
  std::memcpy(buf.data(), text.data(), text.size());
  buf[text.size()] = '\0';
  return true;
}

enum class NumParse : uint8_t { kOk, kBad, kRange, kNotFinite };

NumParse parse_int(std::string_view text, int32_t& out) {
  std::array<char, kValueTextSize> buf{};
  if (text.empty() || !to_cstr(text, buf)) return NumParse::kBad;
  const char* p = buf.data();
  int base = kDecimalBase;
  const char* digits = (*p == '-' || *p == '+') ? p + 1 : p;
  if (digits[0] == '0' && (digits[1] == 'x' || digits[1] == 'X')) base = kHexBase;
  if (*digits == '\0' || *digits == ' ') return NumParse::kBad;
  errno = 0;
  char* end = nullptr;
  const long long v = std::strtoll(p, &end, base);
  if (end != p + text.size()) return NumParse::kBad;
  if (errno == ERANGE || v < INT32_MIN || v > INT32_MAX) return NumParse::kRange;
  out = static_cast<int32_t>(v);
  return NumParse::kOk;
}

NumParse parse_float(std::string_view text, float& out) {
  std::array<char, kValueTextSize> buf{};
  if (text.empty() || !to_cstr(text, buf)) return NumParse::kBad;
  const char* p = buf.data();
  errno = 0;
  char* end = nullptr;
  const float v = std::strtof(p, &end);
  if (end == p || end != p + text.size()) return NumParse::kBad;
  if (!std::isfinite(v)) return errno == ERANGE ? NumParse::kRange : NumParse::kNotFinite;
  out = v;
  return NumParse::kOk;
}

void put_u16(std::byte* p, uint16_t v) {
  p[0] = static_cast<std::byte>(v & 0xFFu);
  p[1] = static_cast<std::byte>(v >> 8);
}
void put_u32(std::byte* p, uint32_t v) {
  for (int i = 0; i < 4; ++i) p[i] = static_cast<std::byte>((v >> (8 * i)) & 0xFFu);
}
uint16_t get_u16(const std::byte* p) {
  return static_cast<uint16_t>(std::to_integer<uint16_t>(p[0]) |
                               (std::to_integer<uint16_t>(p[1]) << 8));
}
uint32_t get_u32(const std::byte* p) {
  uint32_t v = 0;
  for (int i = 0; i < 4; ++i) v |= std::to_integer<uint32_t>(p[i]) << (8 * i);
  return v;
}

std::size_t name_length(const char* name) {
  std::size_t n = 0;
  while (n < kMaxNameLength && name[n] != '\0') ++n;
  return n;
}

}  // namespace

const char* to_string(Type t) {
  switch (t) {
    case Type::kInt32: return "int32";
    case Type::kFloat: return "float";
    case Type::kBool: return "bool";
    case Type::kEnum: return "enum";
  }
  return "?";
}

const char* to_string(DefError e) {
  switch (e) {
    case DefError::kNone: return "ok";
    case DefError::kBadName: return "name empty, longer than 16 or not [a-z0-9_]";
    case DefError::kBadRange: return "min greater than max or bound not finite";
    case DefError::kDefaultOutOfRange: return "default outside [min, max]";
    case DefError::kBadEnum: return "enum names missing, null or too many";
    case DefError::kDuplicateName: return "name defined twice";
  }
  return "?";
}

const char* to_string(Error e) {
  switch (e) {
    case Error::kUnknownName: return "unknown parameter";
    case Error::kOutOfRange: return "value out of range";
    case Error::kWrongType: return "wrong type";
    case Error::kNotFinite: return "value not finite";
    case Error::kParse: return "invalid value";
    case Error::kTooManyParams: return "too many parameters";
    case Error::kTooManyGroups: return "too many parameter groups";
    case Error::kDuplicateName: return "parameter name already registered";
    case Error::kBadDefinition: return "bad parameter definition";
    case Error::kStorageTooSmall: return "storage too small";
    case Error::kStorageIo: return "storage read/write failed";
  }
  return "?";
}

const char* to_string(LoadStatus s) {
  switch (s) {
    case LoadStatus::kLoaded: return "loaded";
    case LoadStatus::kEmpty: return "no saved parameters, using defaults";
    case LoadStatus::kBadMagic: return "storage does not hold parameters (bad magic), using defaults";
    case LoadStatus::kVersionMismatch: return "saved with another layout version, using defaults";
    case LoadStatus::kBadHeader: return "corrupt header, using defaults";
    case LoadStatus::kTruncated: return "saved image truncated, using defaults";
    case LoadStatus::kCrcMismatch: return "CRC mismatch (corrupt), using defaults";
    case LoadStatus::kReadError: return "storage read failed, using defaults";
  }
  return "?";
}

uint32_t crc32_update(uint32_t state, std::span<const std::byte> data) {
  for (const std::byte b : data) {
    state ^= std::to_integer<uint32_t>(b);
    for (int bit = 0; bit < 8; ++bit) {
      state = (state & 1u) ? (state >> 1) ^ kCrcPoly : state >> 1;
    }
  }
  return state;
}

uint32_t crc32(std::span<const std::byte> data) { return crc32_final(crc32_update(kCrcInit, data)); }

// ---- registration / lookup -----------------------------------------------------------------

std::size_t ParamStore::index_of(const ParamDef* def) const {
  for (std::size_t i = 0; i < count_; ++i) {
    if (defs_[i] == def) return i;
  }
  return count_;
}

Status<Error> ParamStore::add_group(std::span<const ParamDef> group) {
  last_def_error_ = DefError::kNone;
  failed_name_ = {};
  if (groups_ >= kMaxGroups) return unexpected(Error::kTooManyGroups);
  if (group.size() > kMaxParams - count_) return unexpected(Error::kTooManyParams);
  for (std::size_t i = 0; i < group.size(); ++i) {
    const ParamDef& d = group[i];
    const DefError e = check_def(d);
    if (e != DefError::kNone) {
      last_def_error_ = e;
      if (d.name != nullptr) failed_name_ = std::string_view(d.name, name_length(d.name));
      return unexpected(Error::kBadDefinition);
    }
    const std::string_view name(d.name);
    bool duplicate = find(name) != nullptr;
    for (std::size_t j = 0; j < i && !duplicate; ++j) duplicate = names_equal(group[j].name, d.name);
    if (duplicate) {
      failed_name_ = name;
      return unexpected(Error::kDuplicateName);
    }
  }
  for (const ParamDef& d : group) {
    defs_[count_] = &d;
    set_default(count_);
    ++count_;
  }
  ++groups_;
  ++generation_;
  return {};
}

const ParamDef* ParamStore::find(std::string_view name) const {
  auto idx = index_of(name);
  return idx ? defs_[*idx] : nullptr;
}

Expected<std::size_t, Error> ParamStore::index_of(std::string_view name) const {
  if (name.size() > kMaxNameLength) return unexpected(Error::kUnknownName);
  for (std::size_t i = 0; i < count_; ++i) {
    if (name == defs_[i]->name) return i;
  }
  return unexpected(Error::kUnknownName);
}

const ParamDef& ParamStore::def(std::size_t index) const {
  CANOPY_ASSERT(index < count_);
  return *defs_[index];
}

void ParamStore::set_default(std::size_t index) {
  const ParamDef& d = *defs_[index];
  values_[index].i = d.default_i;
  values_[index].f = d.default_f;
}

void ParamStore::reset_to_defaults() {
  for (std::size_t i = 0; i < count_; ++i) set_default(i);
  ++generation_;
}

bool ParamStore::is_default(std::size_t index) const {
  CANOPY_ASSERT(index < count_);
  const ParamDef& d = *defs_[index];
  if (d.type == Type::kFloat) return values_[index].f == d.default_f;
  return values_[index].i == d.default_i;
}

Status<Error> ParamStore::check_value(const ParamDef& d, int32_t i, float f) const {
  if (d.type == Type::kFloat) {
    if (!std::isfinite(f)) return unexpected(Error::kNotFinite);
    if (f < d.min_f || f > d.max_f) return unexpected(Error::kOutOfRange);
    return {};
  }
  if (i < d.min_i || i > d.max_i) return unexpected(Error::kOutOfRange);
  return {};
}

// ---- typed get/set --------------------------------------------------------------------------

Expected<int32_t, Error> ParamStore::get_int(std::string_view name) const {
  auto idx = index_of(name);
  if (!idx) return unexpected(idx.error());
  if (defs_[*idx]->type != Type::kInt32) return unexpected(Error::kWrongType);
  return values_[*idx].i;
}

Expected<float, Error> ParamStore::get_float(std::string_view name) const {
  auto idx = index_of(name);
  if (!idx) return unexpected(idx.error());
  if (defs_[*idx]->type != Type::kFloat) return unexpected(Error::kWrongType);
  return values_[*idx].f;
}

Expected<bool, Error> ParamStore::get_bool(std::string_view name) const {
  auto idx = index_of(name);
  if (!idx) return unexpected(idx.error());
  if (defs_[*idx]->type != Type::kBool) return unexpected(Error::kWrongType);
  return values_[*idx].i != 0;
}

Expected<int32_t, Error> ParamStore::get_enum(std::string_view name) const {
  auto idx = index_of(name);
  if (!idx) return unexpected(idx.error());
  if (defs_[*idx]->type != Type::kEnum) return unexpected(Error::kWrongType);
  return values_[*idx].i;
}

Status<Error> ParamStore::set_int(std::string_view name, int32_t v) {
  auto idx = index_of(name);
  if (!idx) return unexpected(idx.error());
  const ParamDef& d = *defs_[*idx];
  if (d.type != Type::kInt32) return unexpected(Error::kWrongType);
  if (auto s = check_value(d, v, 0.0f); !s) return s;
  values_[*idx].i = v;
  ++generation_;
  return {};
}

Status<Error> ParamStore::set_float(std::string_view name, float v) {
  auto idx = index_of(name);
  if (!idx) return unexpected(idx.error());
  const ParamDef& d = *defs_[*idx];
  if (d.type != Type::kFloat) return unexpected(Error::kWrongType);
  if (auto s = check_value(d, 0, v); !s) return s;
  values_[*idx].f = v;
  ++generation_;
  return {};
}

Status<Error> ParamStore::set_bool(std::string_view name, bool v) {
  auto idx = index_of(name);
  if (!idx) return unexpected(idx.error());
  if (defs_[*idx]->type != Type::kBool) return unexpected(Error::kWrongType);
  values_[*idx].i = v ? 1 : 0;
  ++generation_;
  return {};
}

Status<Error> ParamStore::set_enum(std::string_view name, int32_t index) {
  auto idx = index_of(name);
  if (!idx) return unexpected(idx.error());
  const ParamDef& d = *defs_[*idx];
  if (d.type != Type::kEnum) return unexpected(Error::kWrongType);
  if (auto s = check_value(d, index, 0.0f); !s) return s;
  values_[*idx].i = index;
  ++generation_;
  return {};
}

Expected<Handle, Error> ParamStore::handle(std::string_view name, Type type) const {
  auto idx = index_of(name);
  if (!idx) return unexpected(idx.error());
  if (defs_[*idx]->type != type) return unexpected(Error::kWrongType);
  return Handle{static_cast<uint16_t>(*idx)};
}

int32_t ParamStore::get_int(Handle h) const {
  CANOPY_ASSERT(h.index < count_ && defs_[h.index]->type != Type::kFloat);
  return values_[h.index].i;
}

float ParamStore::get_float(Handle h) const {
  CANOPY_ASSERT(h.index < count_ && defs_[h.index]->type == Type::kFloat);
  return values_[h.index].f;
}

// ---- text -----------------------------------------------------------------------------------

Status<Error> ParamStore::from_string(std::string_view name, std::string_view text) {
  auto idx = index_of(name);
  if (!idx) return unexpected(idx.error());
  const ParamDef& d = *defs_[*idx];
  text = trim(text);
  switch (d.type) {
    case Type::kInt32: {
      int32_t v = 0;
      const NumParse r = parse_int(text, v);
      if (r == NumParse::kRange) return unexpected(Error::kOutOfRange);
      if (r != NumParse::kOk) return unexpected(Error::kParse);
      return set_int(name, v);
    }
    case Type::kFloat: {
      float v = 0.0f;
      const NumParse r = parse_float(text, v);
      if (r == NumParse::kRange) return unexpected(Error::kOutOfRange);
      if (r == NumParse::kNotFinite) return unexpected(Error::kNotFinite);
      if (r != NumParse::kOk) return unexpected(Error::kParse);
      return set_float(name, v);
    }
    case Type::kBool: {
      if (iequals(text, "1") || iequals(text, "on") || iequals(text, "true")) return set_bool(name, true);
      if (iequals(text, "0") || iequals(text, "off") || iequals(text, "false")) return set_bool(name, false);
      return unexpected(Error::kParse);
    }
    case Type::kEnum: {
      for (std::size_t i = 0; i < d.enum_names.size(); ++i) {
        if (iequals(text, d.enum_names[i])) return set_enum(name, static_cast<int32_t>(i));
      }
      int32_t v = 0;
      const NumParse r = parse_int(text, v);
      if (r == NumParse::kRange) return unexpected(Error::kOutOfRange);
      if (r != NumParse::kOk) return unexpected(Error::kParse);
      return set_enum(name, v);
    }
  }
  return unexpected(Error::kParse);
}

namespace {
std::size_t value_text(const ParamDef& d, int32_t i, float f, std::span<char> out) {
  switch (d.type) {
    case Type::kInt32: return fmt(out, "%ld", static_cast<long>(i));
    case Type::kFloat: return fmt(out, "%.7g", static_cast<double>(f));
    case Type::kBool: return fmt(out, "%s", i != 0 ? "ON" : "OFF");
    case Type::kEnum:
      if (i >= 0 && static_cast<std::size_t>(i) < d.enum_names.size()) {
        return fmt(out, "%s", d.enum_names[static_cast<std::size_t>(i)]);
      }
      return fmt(out, "%ld", static_cast<long>(i));
  }
  return 0;
}
}  // namespace

std::size_t ParamStore::to_string(std::size_t index, std::span<char> out) const {
  CANOPY_ASSERT(index < count_);
  return value_text(*defs_[index], values_[index].i, values_[index].f, out);
}

std::size_t ParamStore::default_to_string(std::size_t index, std::span<char> out) const {
  CANOPY_ASSERT(index < count_);
  const ParamDef& d = *defs_[index];
  return value_text(d, d.default_i, d.default_f, out);
}

std::size_t ParamStore::range_to_string(std::size_t index, std::span<char> out) const {
  CANOPY_ASSERT(index < count_);
  const ParamDef& d = *defs_[index];
  switch (d.type) {
    case Type::kInt32:
      return fmt(out, "[%ld, %ld]%s%s", static_cast<long>(d.min_i), static_cast<long>(d.max_i),
                 d.units[0] ? " " : "", d.units);
    case Type::kFloat:
      return fmt(out, "[%.7g, %.7g]%s%s", static_cast<double>(d.min_f), static_cast<double>(d.max_f),
                 d.units[0] ? " " : "", d.units);
    case Type::kBool: return fmt(out, "ON, OFF");
    case Type::kEnum: {
      std::size_t n = 0;
      if (!out.empty()) out[0] = '\0';
      for (std::size_t i = 0; i < d.enum_names.size(); ++i) {
        n = append(out, n, "%s%s", i ? ", " : "", d.enum_names[i]);
      }
      return n;
    }
  }
  return 0;
}

std::size_t ParamStore::explain(Error e, std::string_view name, std::string_view text,
                                std::span<char> out) const {
  const int nlen = static_cast<int>(name.size() > kValueTextSize ? kValueTextSize : name.size());
  const int tlen = static_cast<int>(text.size() > kValueTextSize ? kValueTextSize : text.size());
  auto idx = index_of(name);
  if (!idx || e == Error::kUnknownName) {
    return fmt(out, "unknown parameter '%.*s'", nlen, name.data());
  }
  const ParamDef& d = *defs_[*idx];
  char range[kValueTextSize * 4];
  range_to_string(*idx, range);
  switch (e) {
    case Error::kOutOfRange:
      return fmt(out, "%s: %.*s out of range %s", d.name, tlen, text.data(), range);
    case Error::kNotFinite:
      return fmt(out, "%s: '%.*s' is not a finite number", d.name, tlen, text.data());
    case Error::kParse:
      if (d.type == Type::kEnum || d.type == Type::kBool) {
        return fmt(out, "%s: '%.*s' is not one of %s", d.name, tlen, text.data(), range);
      }
      return fmt(out, "%s: '%.*s' is not a valid %s", d.name, tlen, text.data(), params::to_string(d.type));
    case Error::kWrongType:
      return fmt(out, "%s is a %s parameter", d.name, params::to_string(d.type));
    default:
      return fmt(out, "%s: %s", d.name, params::to_string(e));
  }
}

// ---- persistence ----------------------------------------------------------------------------

Status<Error> ParamStore::save(hal::Storage& storage) const {
  if (storage.size() < image_bytes()) return unexpected(Error::kStorageTooSmall);
  std::array<std::byte, kHeaderBytes> header{};
  put_u32(&header[0], kStorageMagic);
  put_u16(&header[4], kLayoutVersion);
  put_u16(&header[6], static_cast<uint16_t>(count_));
  put_u32(&header[8], static_cast<uint32_t>(count_ * kRecordBytes));
  uint32_t crc = crc32_update(kCrcInit, std::span<const std::byte>(header.data(), kHeaderCrcCovered));
  for (std::size_t i = 0; i < count_; ++i) {
    std::array<std::byte, kRecordBytes> rec{};
    const ParamDef& d = *defs_[i];
    std::memcpy(rec.data(), d.name, name_length(d.name));
    rec[kMaxNameLength] = static_cast<std::byte>(d.type);
    const uint32_t bits = d.type == Type::kFloat ? std::bit_cast<uint32_t>(values_[i].f)
                                                 : static_cast<uint32_t>(values_[i].i);
    put_u32(&rec[kRecordBytes - 4], bits);
    crc = crc32_update(crc, rec);
    if (!storage.write(kHeaderBytes + i * kRecordBytes, rec)) return unexpected(Error::kStorageIo);
  }
  put_u32(&header[kHeaderCrcCovered], crc32_final(crc));
  if (!storage.write(0, header)) return unexpected(Error::kStorageIo);
  return {};
}

LoadReport ParamStore::load(hal::Storage& storage) {
  LoadReport rep;
  reset_to_defaults();
  auto fail = [&rep](LoadStatus s) {
    rep.status = s;
    rep.used_defaults = true;
    return rep;
  };
  std::array<std::byte, kHeaderBytes> header{};
  if (storage.size() < kHeaderBytes) return fail(LoadStatus::kTruncated);
  if (!storage.read(0, header)) return fail(LoadStatus::kReadError);
  const uint32_t magic = get_u32(&header[0]);
  if (magic == kErasedWord || magic == 0) {
    bool blank = true;
    for (const std::byte b : header) blank = blank && (b == header[0]);
    if (blank) return fail(LoadStatus::kEmpty);
  }
  if (magic != kStorageMagic) return fail(LoadStatus::kBadMagic);
  rep.stored_version = get_u16(&header[4]);
  if (rep.stored_version != kLayoutVersion) return fail(LoadStatus::kVersionMismatch);
  const std::size_t count = get_u16(&header[6]);
  const std::size_t payload = get_u32(&header[8]);
  if (payload != count * kRecordBytes) return fail(LoadStatus::kBadHeader);
  if (payload > storage.size() - kHeaderBytes) return fail(LoadStatus::kTruncated);

  // Pass 1: verify. Nothing is applied unless the whole image checks out.
  uint32_t crc = crc32_update(kCrcInit, std::span<const std::byte>(header.data(), kHeaderCrcCovered));
  std::array<std::byte, kRecordBytes> rec{};
  for (std::size_t i = 0; i < count; ++i) {
    if (!storage.read(kHeaderBytes + i * kRecordBytes, rec)) return fail(LoadStatus::kReadError);
    crc = crc32_update(crc, rec);
  }
  if (crc32_final(crc) != get_u32(&header[kHeaderCrcCovered])) return fail(LoadStatus::kCrcMismatch);

  // Pass 2: apply by name; skip (and report) what does not fit this firmware.
  for (std::size_t i = 0; i < count; ++i) {
    if (!storage.read(kHeaderBytes + i * kRecordBytes, rec)) {
      reset_to_defaults();
      return fail(LoadStatus::kReadError);
    }
    char name[kMaxNameLength + 1] = {};
    std::memcpy(name, rec.data(), kMaxNameLength);
    const std::string_view nv(name, name_length(name));
    auto idx = index_of(nv);
    if (!idx) {
      if (rep.unknown != UINT16_MAX) ++rep.unknown;
      if (rep.unknown_listed < kMaxReportedUnknown) {
        auto& slot = rep.unknown_names[rep.unknown_listed++];
        for (std::size_t c = 0; c < nv.size(); ++c) {
          const char ch = nv[c];
          slot[c] = (ch >= ' ' && ch <= '~') ? ch : '?';  // stored bytes may be anything
        }
      }
      continue;
    }
    const ParamDef& d = *defs_[*idx];
    const uint32_t bits = get_u32(&rec[kRecordBytes - 4]);
    const bool type_ok = std::to_integer<uint8_t>(rec[kMaxNameLength]) == static_cast<uint8_t>(d.type);
    const int32_t iv = static_cast<int32_t>(bits);
    const float fv = std::bit_cast<float>(bits);
    if (!type_ok || !check_value(d, iv, fv)) {
      if (rep.rejected != UINT16_MAX) ++rep.rejected;
      continue;
    }
    if (d.type == Type::kFloat) {
      values_[*idx].f = fv;
    } else {
      values_[*idx].i = iv;
    }
    ++rep.applied;
  }
  ++generation_;
  rep.status = LoadStatus::kLoaded;
  rep.used_defaults = false;
  return rep;
}

}  // namespace canopy::params
