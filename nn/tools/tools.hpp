// nn/tools: host-side helpers behind mtrl-describe, mtrl-infer, mtrl-embed, the tests and
// mtrl-quantize: topology description (JSON / Markdown), aligned file buffers, PPM frames,
// owned float/int8 models (random or quantised from float + activation ranges) and .npy output.
// Host only: allocates, uses the standard library freely; never used on boards.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "nn/engine/engine.hpp"
#include "nn/format/format.hpp"
#include "nn/model/model.hpp"

namespace canopy::nn::tools {

// ---- Description (mtrl-describe) ----------------------------------------------------------
std::string describe_json(const Preset& p);  // one preset object
std::string describe_all_json();             // {"format": ..., "presets": [ ... ]}
std::string describe_markdown();             // the per-preset table of docs/nn.md

// ---- Buffers and files --------------------------------------------------------------------
// Heap bytes aligned to kArenaAlignment (model files are read in place; arenas need it too).
class AlignedBytes {
 public:
  AlignedBytes() = default;
  explicit AlignedBytes(std::size_t n);
  std::byte* data() { return ptr_.get(); }
  const std::byte* data() const { return ptr_.get(); }
  std::size_t size() const { return size_; }
  std::span<std::byte> span() { return {ptr_.get(), size_}; }
  std::span<const std::byte> span() const { return {ptr_.get(), size_}; }

 private:
  struct Free {
    void operator()(std::byte* p) const;
  };
  std::unique_ptr<std::byte, Free> ptr_;
  std::size_t size_ = 0;
};

// Returns false and sets `error` ("cannot open 'f': reason") on failure.
bool read_file(const std::string& path, AlignedBytes& out, std::string& error);
bool write_file(const std::string& path, std::span<const std::byte> bytes, std::string& error);

// ---- PPM (binary P6, maxval 255) ----------------------------------------------------------
struct Image {
  int h = 0;
  int w = 0;
  std::vector<uint8_t> bgr;  // HWC, BGR (PPM stores RGB: channels are swapped on read)
  ImageView view() const { return {bgr.data(), h, w}; }
};
// Errors name the problem: magic, width/height, maxval, truncated pixel data, and (when
// expect_h/expect_w > 0) a size other than the preset's.
bool read_ppm(const std::string& path, Image& out, std::string& error, int expect_h = 0,
              int expect_w = 0);
bool parse_ppm(std::span<const std::byte> bytes, Image& out, std::string& error,
               int expect_h = 0, int expect_w = 0);
std::vector<std::byte> encode_ppm(const Image& img);  // for tests and tools

// ---- Owned models -------------------------------------------------------------------------
// Float model in memory: per tower and layer, weights (OHWI / {out,in}) and biases.
struct FloatModel {
  const Preset* preset = nullptr;
  std::array<std::array<std::vector<float>, kLayersPerTower>, kTowerCount> weight;
  std::array<std::array<std::vector<float>, kLayersPerTower>, kTowerCount> bias;
};

// Activation ranges seen in calibration (real values): input (pixel - mean) and every layer's
// output after ReLU (conv: before pooling; pooling cannot widen the range).
struct Range {
  float min = 0.0f;
  float max = 0.0f;
};
struct ActivationRanges {
  Range input;
  std::array<std::array<Range, kLayersPerTower - 1>, kTowerCount> layer;  // no head entry
};

struct Int8Model {
  const Preset* preset = nullptr;
  float input_scale = 1.0f;
  int32_t input_zp = 0;
  std::array<std::array<std::vector<int8_t>, kLayersPerTower>, kTowerCount> weight;
  std::array<std::array<std::vector<int32_t>, kLayersPerTower>, kTowerCount> bias;
  std::array<std::array<std::vector<float>, kLayersPerTower>, kTowerCount> weight_scale;
  std::array<std::array<float, kLayersPerTower - 1>, kTowerCount> out_scale{};
  std::array<std::array<int32_t, kLayersPerTower - 1>, kTowerCount> out_zp{};
};

// Random float weights (He-like scale so activations stay in range), deterministic per seed.
FloatModel random_float_model(const Preset& p, uint32_t seed);
// Random int8 model: weights in [-127, 127], biases, scales and zero points chosen so that
// outputs use a good part of the int8 range; deterministic per seed.
Int8Model random_int8_model(const Preset& p, uint32_t seed);

// Calibration: pass as FloatEngine observer (ctx = this); widens each layer's range with the
// values it sees (conv layers: the ReLU output before pooling; dense: the layer output) and
// the input range with (pixel - mean). Call add_image() for the input of each frame.
struct RangeCollector {
  ActivationRanges ranges{};
  bool seen_input = false;
  std::array<std::array<bool, kLayersPerTower - 1>, kTowerCount> seen{};
  void add_image(const ImageView& img, float mean = kInputMean);
  static void observe(void* ctx, const LayerObservation& obs);
};

// DESIGN §7: activation (scale, zp) from a range widened to include 0:
// scale = (max - min) / 255, zp = round(-128 - min / scale); a zero-width range gets scale 1.
void activation_quant(Range r, float& scale, int32_t& zp);
// Per-channel symmetric weights (max|w| / 127), int32 biases with scale s_in * s_w[c].
Int8Model quantize_model(const FloatModel& fm, const ActivationRanges& ranges);

std::vector<std::byte> encode_float_model(const FloatModel& m);
std::vector<std::byte> encode_int8_model(const Int8Model& m);
// Copies an encoded model into an aligned buffer (decode needs 16-byte alignment).
AlignedBytes to_aligned(std::span<const std::byte> bytes);

// ---- Embedding (mtrl-embed) --------------------------------------------------------------
// C++ header with the model as `alignas(16) inline constexpr unsigned char k<Name>[]` in
// namespace canopy::nn::embedded (read in place from flash on boards) plus k<Name>Bytes.
// `source` is only quoted in the header comment. The caller validates the model first.
// The header's first line quotes the size and model_crc().
std::string embed_header(std::span<const std::byte> model, const std::string& name,
                         const std::string& source);
// The CRC-32 a model file carries: of every byte before its 4-byte trailer (what the trailer
// holds, and zlib.crc32(file[:-4])). The CRC of the whole file, trailer included, is the same
// constant (0x2144df1c) for every valid file. Fewer than 4 bytes: the CRC of no bytes, 0.
uint32_t model_crc(std::span<const std::byte> model);

// ---- .npy (version 1.0, little-endian, C order) -------------------------------------------
// dtype: "|i1", "<i4", "<f4".
std::vector<std::byte> encode_npy(const void* data, std::size_t elem_bytes, const char* dtype,
                                  std::span<const std::size_t> shape);

}  // namespace canopy::nn::tools
