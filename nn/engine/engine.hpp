// nn/engine: runs an MTRL model on one BGR frame: a float32 reference, an integer-only int8
// reference (TFLite Micro semantics, one op per file) and the optimised int8 engine (fused
// conv+ReLU+pool, im2col + GEMM; AVX2 on x86 builds, SXTB16/SMLAD on bare-metal Cortex-M,
// portable C++ elsewhere) that gives the same bytes and runs as a resumable job in bounded
// units. Call order: prepare() once (validates, precomputes
// multipliers, maps the caller's arena) -> run() / start()+step() many times. Never allocates,
// never throws, never reads a clock; not reentrant (one inference at a time per engine).
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>

#include "firmware/base/base.hpp"
#include "nn/engine/plan.hpp"
#include "nn/format/format.hpp"
#include "nn/model/model.hpp"

namespace canopy::nn {

// x, y, z (position tower), qw, qx, qy, qz (rotation tower), in kOutputNames order.
using Outputs = std::array<float, kOutputCount>;

// One camera frame: HWC, BGR, 8 bits per channel, rows packed (stride = w * 3).
struct ImageView {
  const uint8_t* bgr = nullptr;
  int h = 0;
  int w = 0;
};

enum class EngineErrorCode : uint8_t {
  wrong_kind,            // float engine given an int8 model or the other way round
  arena_too_small,
  arena_misaligned,      // arena base not kArenaAlignment-aligned
  bad_multiplier,        // effective scale s_in*s_w/s_out outside (0, 2^31)
  accumulator_overflow,  // sum |w| * 255 + |bias| could overflow int32 for some channel
  bad_image,             // image size differs from the preset's input
  not_prepared,
  not_started,           // step() with no start() (or after the job finished)
};
const char* engine_error_name(EngineErrorCode c);

struct EngineError {
  EngineErrorCode code;
  std::array<char, 128> message;
  const char* what() const { return message.data(); }
};

// ---- TFLite-compatible fixed-point helpers (DESIGN §7) ----------------------------------
struct QuantizedMultiplier {
  int32_t multiplier;  // Q31, in [2^30, 2^31) or 0
  int32_t shift;       // > 0: left shift, < 0: right shift
};
// frexp + round half away from zero; M == 2^31 -> halve, shift+1; shift < -31 -> 0.
QuantizedMultiplier quantize_multiplier(double real_multiplier);
// SaturatingRoundingDoublingHighMul (gemmlowp).
int32_t srdhm(int32_t a, int32_t b);
// RoundingDivideByPOT (gemmlowp), exponent in [0, 31].
int32_t rounding_divide_by_pot(int32_t x, int exponent);
// Default (double-rounding) MultiplyByQuantizedMultiplier.
int32_t multiply_by_quantized_multiplier(int32_t x, int32_t multiplier, int32_t shift);
// TFLite Quantize: clamp(round(real / scale) + zp, -128, 127), round half away from zero.
int8_t quantize_value(float real, float scale, int32_t zero_point);

// Observes every layer output (for mtrl-infer --dump). `data` points into the arena and is
// valid during the call only. dtype: 1 int8 tensor, 2 int32 head accumulators, 0 float.
struct LayerObservation {
  int tower;             // 0 position, 1 rotation, -1 for the quantised input
  int layer;             // 0..6 (kLayerNames), -1 input
  const char* stage;     // "conv" (before pool), "out" (layer output), "acc" (head int32)
  const void* data;
  int dtype;
  Shape3 shape;
  float scale;           // activation quant of this tensor (int8), 0 otherwise
  int32_t zero_point;
};
using LayerObserver = void (*)(void* ctx, const LayerObservation& obs);

// ---- Float reference ----------------------------------------------------------------------
class FloatEngine {
 public:
  static constexpr std::size_t arena_bytes(const Preset& p) { return float_arena_bytes(p); }
  // The model view (and the file it maps) must outlive the engine.
  Status<EngineError> prepare(const format::ModelView& model, std::span<std::byte> arena);
  Status<EngineError> run(const ImageView& image, Outputs& out);
  void set_observer(LayerObserver fn, void* ctx) { observer_ = fn; observer_ctx_ = ctx; }

 private:
  const format::ModelView* model_ = nullptr;
  std::span<std::byte> arena_;
  LayerObserver observer_ = nullptr;
  void* observer_ctx_ = nullptr;
};

// Per-layer requantisation state shared by the int8 engines (pointers into the arena).
struct Int8Layer {
  const int8_t* weight = nullptr;
  const int32_t* bias = nullptr;
  const int32_t* multiplier = nullptr;  // per output channel (dense/conv)
  const int32_t* shift = nullptr;
  const float* head_scale = nullptr;    // heads: s_in * s_w[c]
  int32_t input_zp = 0;
  int32_t output_zp = 0;
  int32_t act_min = -128;               // fused ReLU: max(-128, output_zp)
  int32_t act_max = 127;
  float input_scale = 0.0f;
  float output_scale = 0.0f;
};

struct Int8Prepared {
  std::array<std::array<Int8Layer, kLayersPerTower>, kTowerCount> layers{};
  const int8_t* input_lut = nullptr;  // 256 entries: pixel -> int8 of (pixel - mean)
  float input_scale = 0.0f;
  int32_t input_zp = 0;
};
// Validates the int8 model (multipliers, accumulator bounds) and fills `prep`, writing its
// tables into `quant` (>= plan().quant.bytes). Used by both int8 engines.
Status<EngineError> prepare_int8(const format::ModelView& model, std::span<std::byte> quant,
                                 Int8Prepared& prep);

// ---- int8 reference (one op per file under nn/engine/reference/) -------------------------
class Int8ReferenceEngine {
 public:
  static constexpr std::size_t arena_bytes(const Preset& p) {
    return int8_reference_arena_bytes(p);
  }
  Status<EngineError> prepare(const format::ModelView& model, std::span<std::byte> arena);
  Status<EngineError> run(const ImageView& image, Outputs& out);
  void set_observer(LayerObserver fn, void* ctx) { observer_ = fn; observer_ctx_ = ctx; }

 private:
  const format::ModelView* model_ = nullptr;
  std::span<std::byte> arena_;
  Int8Prepared prep_{};
  LayerObserver observer_ = nullptr;
  void* observer_ctx_ = nullptr;
};

// ---- Optimised int8 engine: a resumable job ----------------------------------------------
struct StepResult {
  bool done;           // outputs() valid when true
  uint64_t macs;       // multiply-accumulates done by this call
};

class Int8Engine {
 public:
  static constexpr std::size_t arena_bytes(const Preset& p) { return int8_arena_bytes(p); }
  // "avx2" or "portable": the kernels this build selected.
  static const char* kernels();
  // `model` (and the file it maps) and `arena` (>= arena_bytes, kArenaAlignment-aligned) must
  // outlive the engine. Cost O(weights) once (accumulator bounds).
  Status<EngineError> prepare(const format::ModelView& model, std::span<std::byte> arena);
  // Checks the frame and rewinds the job. The frame's quantisation (H*W*3 table lookups) is
  // done here or, with the Cortex-M4 kernels, as the job's first step() units (8 rows each):
  // the frame must stay valid and unchanged until step() reports done.
  Status<EngineError> start(const ImageView& image);
  // Does at least one unit of work and keeps going while the units done, each counted at its
  // layer's largest unit (in MACs), stay within `budget_macs`; step(0) runs exactly one. A
  // unit is a pooled conv row (AVX2 / portable kernels) or, on the Cortex-M4 kernels, the
  // im2col of a block of a row's windows or a block of windows of one output-channel pair; a
  // dense layer's input widening (Cortex-M4: a part of it), or 4 of its outputs; on the
  // Cortex-M4 kernels also 8 rows of the frame's quantisation, counted as max_unit_macs(). No
  // unit exceeds max_unit_macs(). Results are identical for any sequence of budgets. A
  // real-time caller sizes `budget_macs` from its slot's time and its CPU's cost per MAC (at
  // least max_unit_macs() to run more than one unit per call).
  Expected<StepResult, EngineError> step(uint64_t budget_macs);
  const Outputs& outputs() const { return outputs_; }
  // start() + step(unbounded).
  Status<EngineError> run(const ImageView& image, Outputs& out);
  uint64_t max_unit_macs() const;
  // The unit the next step() starts with (tower, layer, unit within the layer; layer -1: the
  // frame's quantisation); meaningful while a job is active (after start(), before step()
  // reports done).
  struct Position {
    int tower;
    int layer;
    int unit;
  };
  Position position() const {
    return input_unit_ < input_units_ ? Position{0, -1, input_unit_} : Position{tower_, layer_, unit_};
  }
  // Sees the quantised input (in start()) and each layer's output once the layer's last unit
  // is done ("out" int8, heads "acc" int32), like the reference engine's observer.
  void set_observer(LayerObserver fn, void* ctx) { observer_ = fn; observer_ctx_ = ctx; }

 private:
  // Runs up to `count` (>= 1) of the current layer's next units (stopping at the layer's end,
  // and for conv at the end of a row); returns how many it ran.
  int do_units(int count, uint64_t& macs);
  // Quantises the frame's next `units` units of rows (all of it when input_units_ is 0).
  void quantize_rows(int units);
  uint64_t next_unit_macs() const;

  // Per layer, kept from prepare() (the cursor reads them on every unit).
  struct LayerJob {
    LayerSpec spec;
    int units;
    int row_parts;  // conv: units per pooled row
    int widen_parts;  // dense: units widening the input, before the output blocks
    uint64_t unit_macs;
  };
  const format::ModelView* model_ = nullptr;
  std::span<std::byte> arena_;
  ArenaPlan plan_{};   // plan_fused_int8(preset), kept from prepare()
  std::array<std::array<LayerJob, kLayersPerTower>, kTowerCount> jobs_{};
  Int8Prepared prep_{};
  Outputs outputs_{};
  // The frame's quantisation as units (0: in start()); the frame is read until the last.
  int input_units_ = 0;
  int input_unit_ = 0;
  uint64_t input_unit_macs_ = 0;
  const uint8_t* image_ = nullptr;
  // Job cursor: tower, layer, unit (pooled output row for conv, output block for dense).
  bool active_ = false;
  int tower_ = 0;
  int layer_ = 0;
  int unit_ = 0;
  LayerObserver observer_ = nullptr;
  void* observer_ctx_ = nullptr;
};

}  // namespace canopy::nn
