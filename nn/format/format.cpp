// Model file decode / encode. Layout and rules: docs/nn-format.md.
#include "nn/format/format.hpp"

#include <bit>
#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <cstring>

namespace canopy::nn::format {
namespace {

static_assert(std::endian::native == std::endian::little, "model files are little-endian");

// Header field offsets (docs/nn-format.md, "Header").
constexpr std::size_t kOffMagic = 0;
constexpr std::size_t kOffVersion = 8;
constexpr std::size_t kOffHeaderBytes = 10;
constexpr std::size_t kOffFileBytes = 12;
constexpr std::size_t kOffPresetName = 16;
constexpr std::size_t kOffPresetId = 32;
constexpr std::size_t kOffKind = 33;
constexpr std::size_t kOffTensorCount = 34;
constexpr std::size_t kOffInputH = 36;
constexpr std::size_t kOffInputW = 38;
constexpr std::size_t kOffInputC = 40;
constexpr std::size_t kOffConv = 42;    // 3 x u16
constexpr std::size_t kOffDense = 48;   // 3 x u16
constexpr std::size_t kOffEntryBytes = 54;
constexpr std::size_t kOffTableOffset = 56;
constexpr std::size_t kOffInputMean = 60;
// Tensor entry field offsets.
constexpr std::size_t kEntName = 0;
constexpr std::size_t kEntDType = 40;
constexpr std::size_t kEntRank = 41;
constexpr std::size_t kEntQuant = 42;
constexpr std::size_t kEntQuantAxis = 43;
constexpr std::size_t kEntShape = 44;  // 4 x u32
constexpr std::size_t kEntDataOffset = 60;
constexpr std::size_t kEntDataBytes = 64;
constexpr std::size_t kEntQuantOffset = 68;
constexpr std::size_t kEntQuantCount = 72;
constexpr int kInt8Min = -128;
constexpr int kInt8Max = 127;

constexpr std::array<uint32_t, 256> make_crc_table() {
  std::array<uint32_t, 256> t{};
  for (uint32_t i = 0; i < 256; ++i) {
    uint32_t c = i;
    for (int k = 0; k < 8; ++k) c = (c & 1u) ? (0xEDB88320u ^ (c >> 1)) : (c >> 1);
    t[i] = c;
  }
  return t;
}
constexpr std::array<uint32_t, 256> kCrcTable = make_crc_table();

template <typename T>
T rd(const std::byte* p) {
  T v;
  std::memcpy(&v, p, sizeof(T));
  return v;
}
template <typename T>
void wr(std::byte* p, T v) {
  std::memcpy(p, &v, sizeof(T));
}

#if defined(__GNUC__)
__attribute__((format(printf, 2, 3)))
#endif
Unexpected<Error> fail(ErrorCode code, const char* fmt, ...) {
  Error e{code, {}};
  va_list args;
  va_start(args, fmt);
  std::vsnprintf(e.message.data(), e.message.size(), fmt, args);
  va_end(args);
  return unexpected(e);
}

// printf %u argument (uint32_t is unsigned long on arm-none-eabi).
constexpr unsigned U(uint32_t v) { return static_cast<unsigned>(v); }

constexpr uint32_t align_up(uint32_t v, uint32_t a) { return (v + a - 1) / a * a; }

// Copies a NUL-padded fixed field into a terminated string; false if not terminated.
bool fixed_string(const std::byte* p, std::size_t n, std::array<char, kNameBytes + 1>& out) {
  std::size_t len = 0;
  while (len < n && p[len] != std::byte{0}) ++len;
  if (len == n) return false;
  std::memcpy(out.data(), p, len);
  out[len] = '\0';
  return true;
}

enum class Role : uint8_t { weight, bias, output, input };

struct Expect {
  std::array<char, kNameBytes> name;
  std::string_view view;
  Role role;
  int tower;
  int layer;
  bool seen;
};

// 2 towers x 7 layers x (weight, bias, out) + input.
constexpr std::size_t kMaxExpected = kTowerCount * kLayersPerTower * 3 + 1;

std::size_t expected_tensors(ModelKind kind, std::array<Expect, kMaxExpected>& list) {
  std::size_t n = 0;
  if (kind == ModelKind::int8) {
    Expect& e = list[n++];
    std::memcpy(e.name.data(), "input", 6);
    e.view = std::string_view(e.name.data(), 5);
    e.role = Role::input;
    e.tower = -1;
    e.layer = -1;
    e.seen = false;
  }
  for (int t = 0; t < kTowerCount; ++t) {
    for (int l = 0; l < kLayersPerTower; ++l) {
      const bool has_out = kind == ModelKind::int8 && l != kLayersPerTower - 1;
      const Role roles[3] = {Role::weight, Role::bias, Role::output};
      const std::string_view suffix[3] = {"weight", "bias", "out"};
      for (int r = 0; r < (has_out ? 3 : 2); ++r) {
        Expect& e = list[n++];
        e.view = tensor_name(e.name, t, l, suffix[r]);
        e.role = roles[r];
        e.tower = t;
        e.layer = l;
        e.seen = false;
      }
    }
  }
  return n;
}

void format_shape(char* buf, std::size_t n, int rank, const uint32_t* shape) {
  std::size_t used = 0;
  used += static_cast<std::size_t>(std::snprintf(buf, n, "["));
  for (int i = 0; i < rank && used < n; ++i) {
    used += static_cast<std::size_t>(
        std::snprintf(buf + used, n - used, i ? ",%u" : "%u", static_cast<unsigned>(shape[i])));
  }
  if (used < n) std::snprintf(buf + used, n - used, "]");
}

}  // namespace

uint32_t crc32(std::span<const std::byte> bytes, uint32_t crc) {
  crc = ~crc;
  for (std::byte b : bytes) {
    crc = kCrcTable[(crc ^ static_cast<uint32_t>(b)) & 0xFFu] ^ (crc >> 8);
  }
  return ~crc;
}

const char* error_code_name(ErrorCode c) {
  switch (c) {
    case ErrorCode::truncated: return "truncated";
    case ErrorCode::trailing_bytes: return "trailing_bytes";
    case ErrorCode::bad_magic: return "bad_magic";
    case ErrorCode::bad_version: return "bad_version";
    case ErrorCode::bad_header: return "bad_header";
    case ErrorCode::crc_mismatch: return "crc_mismatch";
    case ErrorCode::wrong_preset: return "wrong_preset";
    case ErrorCode::topology_mismatch: return "topology_mismatch";
    case ErrorCode::bad_kind: return "bad_kind";
    case ErrorCode::bad_tensor_table: return "bad_tensor_table";
    case ErrorCode::bad_dtype: return "bad_dtype";
    case ErrorCode::shape_mismatch: return "shape_mismatch";
    case ErrorCode::bad_data_range: return "bad_data_range";
    case ErrorCode::bad_quant: return "bad_quant";
    case ErrorCode::non_finite: return "non_finite";
    case ErrorCode::value_out_of_range: return "value_out_of_range";
    case ErrorCode::buffer_too_small: return "buffer_too_small";
    case ErrorCode::misaligned_buffer: return "misaligned_buffer";
  }
  return "unknown";
}

std::string_view tensor_name(std::array<char, kNameBytes>& buf, int tower, int layer,
                             std::string_view suffix) {
  const std::string_view p = kTowerPrefix[static_cast<std::size_t>(tower)];
  const std::string_view l = kLayerNames[static_cast<std::size_t>(layer)];
  const int n = std::snprintf(buf.data(), buf.size(), "%.*s.%.*s.%.*s",
                              static_cast<int>(p.size()), p.data(), static_cast<int>(l.size()),
                              l.data(), static_cast<int>(suffix.size()), suffix.data());
  return std::string_view(buf.data(), static_cast<std::size_t>(n));
}

Expected<ModelView, Error> decode(std::span<const std::byte> file, const Preset& expected) {
  const std::byte* b = file.data();
  const std::size_t size = file.size();
  if (size < kHeaderBytes + kCrcBytes) {
    return fail(ErrorCode::truncated, "truncated: file has %zu bytes, a model needs at least %u",
                size, U(kHeaderBytes + kCrcBytes));
  }
  if (std::memcmp(b + kOffMagic, kMagic.data(), kMagic.size()) != 0) {
    return fail(ErrorCode::bad_magic, "bad magic: expected \"CNPYMTRL\" at offset 0");
  }
  const uint16_t version = rd<uint16_t>(b + kOffVersion);
  if (version != kVersion) {
    return fail(ErrorCode::bad_version, "unsupported version %u (this build reads %u)",
                static_cast<unsigned>(version), static_cast<unsigned>(kVersion));
  }
  const uint16_t header_bytes = rd<uint16_t>(b + kOffHeaderBytes);
  const uint16_t entry_bytes = rd<uint16_t>(b + kOffEntryBytes);
  if (header_bytes != kHeaderBytes || entry_bytes != kTensorEntryBytes) {
    return fail(ErrorCode::bad_header, "bad header: header_bytes %u (want %u), entry_bytes %u (want %u)",
                static_cast<unsigned>(header_bytes), U(kHeaderBytes),
                static_cast<unsigned>(entry_bytes), U(kTensorEntryBytes));
  }
  const uint32_t file_bytes = rd<uint32_t>(b + kOffFileBytes);
  if (size < file_bytes) {
    return fail(ErrorCode::truncated, "truncated: header says %u bytes, file has %zu",
                U(file_bytes), size);
  }
  if (size > file_bytes) {
    return fail(ErrorCode::trailing_bytes, "trailing bytes: header says %u bytes, file has %zu",
                U(file_bytes), size);
  }
  const uint32_t tensor_count = rd<uint16_t>(b + kOffTensorCount);
  const uint32_t table = rd<uint32_t>(b + kOffTableOffset);
  const uint32_t body_end = file_bytes - kCrcBytes;
  if (table < kHeaderBytes || table % kQuantAlignment != 0 ||
      uint64_t{table} + uint64_t{tensor_count} * kTensorEntryBytes > body_end) {
    return fail(ErrorCode::bad_header,
                "bad header: tensor table (offset %u, %u entries) outside the file (%u bytes)",
                U(table), U(tensor_count), U(file_bytes));
  }
  const uint32_t stored_crc = rd<uint32_t>(b + body_end);
  const uint32_t crc = crc32(file.first(body_end));
  if (crc != stored_crc) {
    return fail(ErrorCode::crc_mismatch, "CRC-32 mismatch: stored 0x%08x, computed 0x%08x",
                static_cast<unsigned>(stored_crc), static_cast<unsigned>(crc));
  }
  if (reinterpret_cast<uintptr_t>(b) % kDataAlignment != 0) {
    return fail(ErrorCode::misaligned_buffer, "model buffer is not %u-byte aligned",
                U(kDataAlignment));
  }

  // Preset and topology.
  std::array<char, kNameBytes + 1> pname{};
  if (!fixed_string(b + kOffPresetName, kPresetNameBytes, pname)) {
    return fail(ErrorCode::bad_header, "bad header: preset name is not NUL-terminated");
  }
  const uint8_t preset_id = rd<uint8_t>(b + kOffPresetId);
  if (std::string_view(pname.data()) != expected.name || preset_id != expected.id) {
    return fail(ErrorCode::wrong_preset,
                "wrong preset: file is '%s' (id %u), this engine runs '%.*s' (id %u)",
                pname.data(), static_cast<unsigned>(preset_id),
                static_cast<int>(expected.name.size()), expected.name.data(),
                static_cast<unsigned>(expected.id));
  }
  struct Dim {
    const char* what;
    std::size_t off;
    int want;
  };
  const Dim dims[] = {
      {"input_h", kOffInputH, expected.input_h},
      {"input_w", kOffInputW, expected.input_w},
      {"input_c", kOffInputC, kInputChannels},
      {"conv_channels[0]", kOffConv, expected.conv_channels[0]},
      {"conv_channels[1]", kOffConv + 2, expected.conv_channels[1]},
      {"conv_channels[2]", kOffConv + 4, expected.conv_channels[2]},
      {"dense_widths[0]", kOffDense, expected.dense_widths[0]},
      {"dense_widths[1]", kOffDense + 2, expected.dense_widths[1]},
      {"dense_widths[2]", kOffDense + 4, expected.dense_widths[2]},
  };
  for (const Dim& d : dims) {
    const int got = rd<uint16_t>(b + d.off);
    if (got != d.want) {
      return fail(ErrorCode::topology_mismatch,
                  "topology mismatch for preset '%s': %s is %d in the file, %d in this build",
                  pname.data(), d.what, got, d.want);
    }
  }
  const uint8_t kind_raw = rd<uint8_t>(b + kOffKind);
  if (kind_raw > static_cast<uint8_t>(ModelKind::int8)) {
    return fail(ErrorCode::bad_kind, "unknown model kind %u (0 float32, 1 int8)",
                static_cast<unsigned>(kind_raw));
  }
  ModelView view{};
  view.preset = &expected;
  view.kind = static_cast<ModelKind>(kind_raw);
  view.input_mean = rd<float>(b + kOffInputMean);
  if (!std::isfinite(view.input_mean)) {
    return fail(ErrorCode::non_finite, "input_mean is not finite");
  }

  std::array<Expect, kMaxExpected> want{};
  const std::size_t want_n = expected_tensors(view.kind, want);
  const bool int8 = view.kind == ModelKind::int8;

  for (uint32_t i = 0; i < tensor_count; ++i) {
    const std::byte* ent = b + table + i * kTensorEntryBytes;
    std::array<char, kNameBytes + 1> name{};
    if (!fixed_string(ent + kEntName, kNameBytes, name)) {
      return fail(ErrorCode::bad_tensor_table, "tensor entry %u: name is not NUL-terminated", U(i));
    }
    const std::string_view nv(name.data());
    Expect* ex = nullptr;
    for (std::size_t k = 0; k < want_n; ++k) {
      if (want[k].view == nv) ex = &want[k];
    }
    if (ex == nullptr) {
      return fail(ErrorCode::bad_tensor_table, "unexpected tensor '%s' in a %s model",
                  name.data(), int8 ? "int8" : "float32");
    }
    if (ex->seen) {
      return fail(ErrorCode::bad_tensor_table, "duplicate tensor '%s'", name.data());
    }
    ex->seen = true;

    // Expected dtype, shape, quant.
    DType want_dtype = DType::f32;
    QuantKind want_quant = QuantKind::none;
    int want_rank = 1;
    uint32_t want_shape[kMaxRank] = {0, 0, 0, 0};
    uint32_t want_qcount = 0;
    LayerSpec spec{};
    if (ex->role == Role::input) {
      want_dtype = DType::none;
      want_quant = QuantKind::per_tensor;
      want_qcount = 1;
      want_rank = 3;
      want_shape[0] = static_cast<uint32_t>(expected.input_h);
      want_shape[1] = static_cast<uint32_t>(expected.input_w);
      want_shape[2] = static_cast<uint32_t>(kInputChannels);
    } else {
      spec = layer_spec(expected, ex->tower, ex->layer);
      if (ex->role == Role::weight) {
        want_dtype = int8 ? DType::i8 : DType::f32;
        want_quant = int8 ? QuantKind::per_channel : QuantKind::none;
        want_qcount = int8 ? static_cast<uint32_t>(spec.out_channels) : 0u;
        want_rank = spec.weight_rank;
        for (int k = 0; k < want_rank; ++k)
          want_shape[k] = static_cast<uint32_t>(spec.weight_shape[static_cast<std::size_t>(k)]);
      } else if (ex->role == Role::bias) {
        want_dtype = int8 ? DType::i32 : DType::f32;
        want_shape[0] = static_cast<uint32_t>(spec.out_channels);
      } else {
        want_dtype = DType::none;
        want_quant = QuantKind::per_tensor;
        want_qcount = 1;
        if (spec.kind == LayerKind::conv_relu_pool) {
          want_rank = 3;
          want_shape[0] = static_cast<uint32_t>(spec.out.h);
          want_shape[1] = static_cast<uint32_t>(spec.out.w);
          want_shape[2] = static_cast<uint32_t>(spec.out.c);
        } else {
          want_shape[0] = static_cast<uint32_t>(spec.out_channels);
        }
      }
    }

    const uint8_t dtype_raw = rd<uint8_t>(ent + kEntDType);
    if (dtype_raw != static_cast<uint8_t>(want_dtype)) {
      return fail(ErrorCode::bad_dtype, "tensor '%s': dtype %u, expected %u (0 f32, 1 i8, 2 i32, 3 none)",
                  name.data(), static_cast<unsigned>(dtype_raw),
                  static_cast<unsigned>(want_dtype));
    }
    const int rank = rd<uint8_t>(ent + kEntRank);
    uint32_t shape[kMaxRank];
    for (int k = 0; k < kMaxRank; ++k) shape[k] = rd<uint32_t>(ent + kEntShape + 4u * static_cast<unsigned>(k));
    bool shape_ok = rank == want_rank;
    for (int k = 0; shape_ok && k < kMaxRank; ++k) {
      shape_ok = (k < rank) ? shape[k] == want_shape[k] : shape[k] == 0;
    }
    if (!shape_ok) {
      char got_s[64];
      char want_s[64];
      format_shape(got_s, sizeof got_s, rank > kMaxRank ? kMaxRank : rank, shape);
      format_shape(want_s, sizeof want_s, want_rank, want_shape);
      return fail(ErrorCode::shape_mismatch, "tensor '%s': shape %s (rank %d), preset '%.*s' needs %s",
                  name.data(), got_s, rank, static_cast<int>(expected.name.size()),
                  expected.name.data(), want_s);
    }
    uint64_t count = 1;
    for (int k = 0; k < rank; ++k) count *= shape[k];

    TensorView tv{};
    tv.dtype = want_dtype;
    const uint32_t data_offset = rd<uint32_t>(ent + kEntDataOffset);
    const uint32_t data_bytes = rd<uint32_t>(ent + kEntDataBytes);
    const uint64_t need_bytes = count * dtype_bytes(want_dtype);
    if (data_bytes != need_bytes) {
      return fail(ErrorCode::bad_data_range, "tensor '%s': data_bytes %u, shape needs %llu",
                  name.data(), U(data_bytes), static_cast<unsigned long long>(need_bytes));
    }
    if (want_dtype != DType::none) {
      if (data_offset % kDataAlignment != 0 || data_offset < table ||
          uint64_t{data_offset} + data_bytes > body_end) {
        return fail(ErrorCode::bad_data_range,
                    "tensor '%s': data [%u, +%u) outside the file body (%u bytes) or not %u-aligned",
                    name.data(), U(data_offset), U(data_bytes), U(body_end), U(kDataAlignment));
      }
      tv.data = b + data_offset;
      tv.bytes = data_bytes;
    }

    const uint8_t quant_raw = rd<uint8_t>(ent + kEntQuant);
    const uint8_t quant_axis = rd<uint8_t>(ent + kEntQuantAxis);
    const uint32_t qoff = rd<uint32_t>(ent + kEntQuantOffset);
    const uint32_t qcount = rd<uint32_t>(ent + kEntQuantCount);
    if (quant_raw != static_cast<uint8_t>(want_quant) || qcount != want_qcount ||
        quant_axis != 0) {
      return fail(ErrorCode::bad_quant,
                  "tensor '%s': quant kind %u axis %u count %u, expected kind %u axis 0 count %u",
                  name.data(), static_cast<unsigned>(quant_raw), static_cast<unsigned>(quant_axis),
                  U(qcount), static_cast<unsigned>(want_quant), U(want_qcount));
    }
    if (qcount > 0) {
      if (qoff % kQuantAlignment != 0 || qoff < table ||
          uint64_t{qoff} + uint64_t{qcount} * 8u > body_end) {
        return fail(ErrorCode::bad_quant, "tensor '%s': quant record at %u (+%u) outside the file body",
                    name.data(), U(qoff), U(qcount * 8u));
      }
      tv.quant = want_quant;
      tv.quant_count = qcount;
      tv.scales = reinterpret_cast<const float*>(b + qoff);
      tv.zero_points = reinterpret_cast<const int32_t*>(b + qoff + 4u * qcount);
      for (uint32_t q = 0; q < qcount; ++q) {
        const float s = tv.scales[q];
        const int32_t zp = tv.zero_points[q];
        if (!std::isfinite(s) || !(s > 0.0f)) {
          return fail(ErrorCode::bad_quant, "tensor '%s': scale[%u] = %g is not finite and > 0",
                      name.data(), U(q), static_cast<double>(s));
        }
        const bool weight = ex->role == Role::weight;
        if ((weight && zp != 0) || zp < kInt8Min || zp > kInt8Max) {
          return fail(ErrorCode::bad_quant, "tensor '%s': zero_point[%u] = %d (%s)", name.data(),
                      U(q), static_cast<int>(zp), weight ? "weights are symmetric: 0" : "[-128, 127]");
        }
      }
    }

    if (want_dtype == DType::f32) {
      const float* f = tv.f32();
      for (uint64_t k = 0; k < count; ++k) {
        if (!std::isfinite(f[k])) {
          return fail(ErrorCode::non_finite, "tensor '%s': element %llu is %s", name.data(),
                      static_cast<unsigned long long>(k), std::isnan(f[k]) ? "NaN" : "Inf");
        }
      }
    } else if (want_dtype == DType::i8) {
      const int8_t* q = tv.i8();
      for (uint64_t k = 0; k < count; ++k) {
        if (q[k] == INT8_MIN) {
          return fail(ErrorCode::value_out_of_range,
                      "tensor '%s': element %llu is -128 (int8 weights must be in [-127, 127])",
                      name.data(), static_cast<unsigned long long>(k));
        }
      }
    }

    if (ex->role == Role::input) {
      view.input = tv;
    } else {
      LayerTensors& lt = view.layers[static_cast<std::size_t>(ex->tower)]
                                    [static_cast<std::size_t>(ex->layer)];
      (ex->role == Role::weight ? lt.weight : ex->role == Role::bias ? lt.bias : lt.output) = tv;
    }
  }
  for (std::size_t k = 0; k < want_n; ++k) {
    if (!want[k].seen) {
      return fail(ErrorCode::bad_tensor_table, "missing tensor '%.*s' in a %s model",
                  static_cast<int>(want[k].view.size()), want[k].view.data(),
                  int8 ? "int8" : "float32");
    }
  }
  return view;
}

Expected<const Preset*, Error> peek_preset(std::span<const std::byte> file) {
  const std::byte* b = file.data();
  if (file.size() < kHeaderBytes + kCrcBytes) {
    return fail(ErrorCode::truncated, "truncated: file has %zu bytes, a model needs at least %u",
                file.size(), U(kHeaderBytes + kCrcBytes));
  }
  if (std::memcmp(b + kOffMagic, kMagic.data(), kMagic.size()) != 0) {
    return fail(ErrorCode::bad_magic, "bad magic: expected \"CNPYMTRL\" at offset 0");
  }
  const uint16_t version = rd<uint16_t>(b + kOffVersion);
  if (version != kVersion) {
    return fail(ErrorCode::bad_version, "unsupported version %u (this build reads %u)",
                static_cast<unsigned>(version), static_cast<unsigned>(kVersion));
  }
  std::array<char, kNameBytes + 1> pname{};
  if (!fixed_string(b + kOffPresetName, kPresetNameBytes, pname)) {
    return fail(ErrorCode::bad_header, "bad header: preset name is not NUL-terminated");
  }
  const Preset* p = find_preset(std::string_view(pname.data()));
  if (p == nullptr) {
    return fail(ErrorCode::wrong_preset, "unknown preset '%s' (known: paper, f405)", pname.data());
  }
  return p;
}

Expected<ModelView, Error> decode(std::span<const std::byte> file, const Preset& expected,
                                  ModelKind kind) {
  Expected<ModelView, Error> r = decode(file, expected);
  if (r && r->kind != kind) {
    return fail(ErrorCode::bad_kind, "model kind is %s, this engine needs %s",
                r->kind == ModelKind::int8 ? "int8" : "float32",
                kind == ModelKind::int8 ? "int8" : "float32");
  }
  return r;
}

namespace {
struct Layout {
  uint32_t table;
  uint32_t data_begin;
  uint32_t quant_begin;
  uint32_t crc_at;
  uint32_t total;
};

uint32_t tensor_bytes(const TensorSource& t) {
  uint32_t count = 1;
  for (int k = 0; k < t.rank; ++k) count *= t.shape[static_cast<std::size_t>(k)];
  return count * dtype_bytes(t.dtype);
}

Layout layout(const ModelDesc& d) {
  Layout l{};
  l.table = kHeaderBytes;
  uint32_t at = l.table + static_cast<uint32_t>(d.tensors.size()) * kTensorEntryBytes;
  at = align_up(at, kDataAlignment);
  l.data_begin = at;
  for (const TensorSource& t : d.tensors) {
    if (t.dtype == DType::none) continue;
    at = align_up(at, kDataAlignment) + tensor_bytes(t);
  }
  at = align_up(at, kQuantAlignment);
  l.quant_begin = at;
  for (const TensorSource& t : d.tensors) at += t.quant_count * 8u;
  l.crc_at = at;
  l.total = at + kCrcBytes;
  return l;
}
}  // namespace

uint32_t encoded_size(const ModelDesc& desc) { return layout(desc).total; }

Status<Error> encode(const ModelDesc& d, std::span<std::byte> out) {
  const Layout l = layout(d);
  if (out.size() < l.total) {
    return fail(ErrorCode::buffer_too_small, "encode: buffer has %zu bytes, model needs %u",
                out.size(), U(l.total));
  }
  if (d.preset == nullptr || d.tensors.size() > UINT16_MAX) {
    return fail(ErrorCode::bad_header, "encode: no preset or too many tensors");
  }
  std::byte* b = out.data();
  std::memset(b, 0, l.total);
  std::memcpy(b + kOffMagic, kMagic.data(), kMagic.size());
  wr<uint16_t>(b + kOffVersion, kVersion);
  wr<uint16_t>(b + kOffHeaderBytes, static_cast<uint16_t>(kHeaderBytes));
  wr<uint32_t>(b + kOffFileBytes, l.total);
  const std::string_view pn = d.preset->name;
  std::memcpy(b + kOffPresetName, pn.data(), pn.size() < kPresetNameBytes ? pn.size() : kPresetNameBytes - 1);
  wr<uint8_t>(b + kOffPresetId, d.preset->id);
  wr<uint8_t>(b + kOffKind, static_cast<uint8_t>(d.kind));
  wr<uint16_t>(b + kOffTensorCount, static_cast<uint16_t>(d.tensors.size()));
  wr<uint16_t>(b + kOffInputH, static_cast<uint16_t>(d.preset->input_h));
  wr<uint16_t>(b + kOffInputW, static_cast<uint16_t>(d.preset->input_w));
  wr<uint16_t>(b + kOffInputC, static_cast<uint16_t>(kInputChannels));
  for (std::size_t k = 0; k < 3; ++k) {
    wr<uint16_t>(b + kOffConv + 2 * k, static_cast<uint16_t>(d.preset->conv_channels[k]));
    wr<uint16_t>(b + kOffDense + 2 * k, static_cast<uint16_t>(d.preset->dense_widths[k]));
  }
  wr<uint16_t>(b + kOffEntryBytes, static_cast<uint16_t>(kTensorEntryBytes));
  wr<uint32_t>(b + kOffTableOffset, l.table);
  wr<float>(b + kOffInputMean, d.input_mean);

  uint32_t data_at = l.data_begin;
  uint32_t quant_at = l.quant_begin;
  for (std::size_t i = 0; i < d.tensors.size(); ++i) {
    const TensorSource& t = d.tensors[i];
    std::byte* ent = b + l.table + i * kTensorEntryBytes;
    const std::size_t n = t.name.size() < kNameBytes ? t.name.size() : kNameBytes - 1;
    std::memcpy(ent + kEntName, t.name.data(), n);
    wr<uint8_t>(ent + kEntDType, static_cast<uint8_t>(t.dtype));
    wr<uint8_t>(ent + kEntRank, static_cast<uint8_t>(t.rank));
    wr<uint8_t>(ent + kEntQuant, static_cast<uint8_t>(t.quant));
    wr<uint8_t>(ent + kEntQuantAxis, t.quant_axis);
    for (std::size_t k = 0; k < kMaxRank; ++k) {
      wr<uint32_t>(ent + kEntShape + 4 * k, static_cast<int>(k) < t.rank ? t.shape[k] : 0u);
    }
    const uint32_t bytes = tensor_bytes(t);
    if (t.dtype != DType::none) {
      data_at = align_up(data_at, kDataAlignment);
      wr<uint32_t>(ent + kEntDataOffset, data_at);
      if (t.data != nullptr && bytes > 0) std::memcpy(b + data_at, t.data, bytes);
      data_at += bytes;
    }
    wr<uint32_t>(ent + kEntDataBytes, bytes);
    if (t.quant_count > 0) {
      wr<uint32_t>(ent + kEntQuantOffset, quant_at);
      wr<uint32_t>(ent + kEntQuantCount, t.quant_count);
      if (t.scales != nullptr) std::memcpy(b + quant_at, t.scales, 4u * t.quant_count);
      if (t.zero_points != nullptr)
        std::memcpy(b + quant_at + 4u * t.quant_count, t.zero_points, 4u * t.quant_count);
      quant_at += 8u * t.quant_count;
    }
  }
  wr<uint32_t>(b + l.crc_at, crc32(std::span<const std::byte>(b, l.crc_at)));
  return {};
}

}  // namespace canopy::nn::format
