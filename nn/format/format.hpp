// nn/format: the MTRL model file (float32 and int8 models share one container; spec in
// docs/nn-format.md). Reads a file IN PLACE (views point into the caller's buffer, e.g. flash)
// after validating everything; encodes into a caller-supplied buffer. Never allocates, never
// throws; not for interrupt context (CRC over the whole file costs O(size)).
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>
#include <string_view>

#include "firmware/base/base.hpp"
#include "nn/model/model.hpp"

namespace canopy::nn::format {

// ---- On-disk constants (little-endian) ---------------------------------------------------
inline constexpr std::array<char, 8> kMagic = {'C', 'N', 'P', 'Y', 'M', 'T', 'R', 'L'};
inline constexpr uint16_t kVersion = 1;
inline constexpr uint32_t kHeaderBytes = 64;
inline constexpr uint32_t kTensorEntryBytes = 80;
inline constexpr uint32_t kCrcBytes = 4;          // trailing CRC-32 of every byte before it
inline constexpr uint32_t kDataAlignment = 16;    // tensor data offsets (and the buffer base)
inline constexpr uint32_t kQuantAlignment = 4;    // quantisation record offsets
inline constexpr std::size_t kNameBytes = 40;     // NUL-padded tensor names
inline constexpr std::size_t kPresetNameBytes = 16;
inline constexpr int kMaxRank = 4;

enum class ModelKind : uint8_t { float32 = 0, int8 = 1 };
enum class DType : uint8_t { f32 = 0, i8 = 1, i32 = 2, none = 3 };  // none: quant params only
enum class QuantKind : uint8_t { none = 0, per_tensor = 1, per_channel = 2 };

constexpr uint32_t dtype_bytes(DType d) {
  return d == DType::f32 ? 4u : d == DType::i32 ? 4u : d == DType::i8 ? 1u : 0u;
}

// CRC-32 (IEEE 802.3, reflected 0xEDB88320, init and final xor 0xFFFFFFFF) == zlib.crc32.
uint32_t crc32(std::span<const std::byte> bytes, uint32_t crc = 0);

// ---- Errors ------------------------------------------------------------------------------
enum class ErrorCode : uint8_t {
  truncated,          // fewer bytes than the header / table / file_bytes needs
  trailing_bytes,     // more bytes than file_bytes
  bad_magic,
  bad_version,
  bad_header,         // header_bytes / entry size / table offset inconsistent
  crc_mismatch,
  wrong_preset,       // file's preset name/id is not the one expected
  topology_mismatch,  // preset dimensions in the header differ from the compiled preset
  bad_kind,           // model kind unknown or not the one the engine wants
  bad_tensor_table,   // name not terminated, unknown, duplicate or missing tensor
  bad_dtype,
  shape_mismatch,
  bad_data_range,     // offset/size outside file, misaligned, size != shape * dtype
  bad_quant,          // quant kind/axis/count wrong, scale not finite or <= 0, zp out of range
  non_finite,         // NaN or Inf in a float tensor
  value_out_of_range, // int8 weight == -128 (weights are symmetric in [-127, 127])
  buffer_too_small,   // encode(): output buffer smaller than encoded_size()
  misaligned_buffer,  // decode(): buffer base not kDataAlignment-aligned
};
const char* error_code_name(ErrorCode c);

struct Error {
  ErrorCode code;
  std::array<char, 160> message;  // NUL-terminated, names the field / tensor / values
  const char* what() const { return message.data(); }
};

// ---- Views (point into the decoded buffer) -----------------------------------------------
struct TensorView {
  const std::byte* data = nullptr;  // nullptr for DType::none
  uint32_t bytes = 0;
  DType dtype = DType::none;
  QuantKind quant = QuantKind::none;
  const float* scales = nullptr;        // quant_count entries
  const int32_t* zero_points = nullptr; // quant_count entries
  uint32_t quant_count = 0;

  const float* f32() const { return reinterpret_cast<const float*>(data); }
  const int8_t* i8() const { return reinterpret_cast<const int8_t*>(data); }
  const int32_t* i32() const { return reinterpret_cast<const int32_t*>(data); }
};

struct LayerTensors {
  TensorView weight;  // conv OHWI {Cout,3,3,Cin}; dense/head {out,in}; f32 or i8 per-channel
  TensorView bias;    // {out}; f32 or i32 (int8 model: scale implied s_in * s_w[c], zp 0)
  TensorView output;  // int8 model only: per-tensor activation quant of the layer output
                      // (conv: shared by conv, ReLU and pool); heads have none (float out)
};

struct ModelView {
  const Preset* preset = nullptr;
  ModelKind kind = ModelKind::float32;
  float input_mean = kInputMean;
  TensorView input;  // int8 model only: quant of the (pixel - mean) input tensor
  std::array<std::array<LayerTensors, kLayersPerTower>, kTowerCount> layers{};
};

// Validates and maps `file`. `expected` is the preset this build runs; `kind` the model kind
// wanted (pass nullptr / no kind to accept either). Checks, in order: size, magic, version,
// header, file size, CRC, preset, every tensor (names, dtype, shape vs preset, ranges,
// alignment, quant params, finiteness of floats, int8 weight range). Cost O(file size).
Expected<ModelView, Error> decode(std::span<const std::byte> file, const Preset& expected);
Expected<ModelView, Error> decode(std::span<const std::byte> file, const Preset& expected,
                                  ModelKind kind);

// The preset a file says it was built for (size, magic and version checked, nothing else):
// lets tools pick the preset before decode(). Board builds know their preset and skip this.
Expected<const Preset*, Error> peek_preset(std::span<const std::byte> file);

// ---- Encoding ----------------------------------------------------------------------------
struct TensorSource {
  std::string_view name;
  DType dtype = DType::f32;
  int rank = 0;
  std::array<uint32_t, kMaxRank> shape{};
  const void* data = nullptr;  // dtype_bytes * prod(shape) bytes; nullptr for DType::none
  QuantKind quant = QuantKind::none;
  uint8_t quant_axis = 0;
  const float* scales = nullptr;
  const int32_t* zero_points = nullptr;
  uint32_t quant_count = 0;
};

struct ModelDesc {
  const Preset* preset = nullptr;
  ModelKind kind = ModelKind::float32;
  float input_mean = kInputMean;
  std::span<const TensorSource> tensors;
};

// Exact size of the encoded file. Tensors are laid out in the given order.
uint32_t encoded_size(const ModelDesc& desc);
// Writes the file (header, table, data, quant records, CRC) into out[0, encoded_size).
// Does not validate semantics: run decode() on the result for that.
Status<Error> encode(const ModelDesc& desc, std::span<std::byte> out);

// Canonical tensor names: "<pos|rot>.<conv1..3|fc1..3|head>.<weight|bias|out>", "input".
// Writes into buf (>= kNameBytes) and returns the view.
std::string_view tensor_name(std::array<char, kNameBytes>& buf, int tower, int layer,
                             std::string_view suffix);

}  // namespace canopy::nn::format
