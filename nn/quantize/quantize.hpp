// nn/quantize: post-training int8 quantisation of an MTRL float model. Owns calibration (runs
// the float reference engine over dataset frames and records every activation tensor's range,
// min/max or a percentile) and the int8-vs-float comparison; the scale/zero-point/bias rules
// themselves are nn/tools' quantize_model (DESIGN §7). Host only: allocates, reads files.
#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "nn/engine/engine.hpp"
#include "nn/format/format.hpp"
#include "nn/model/model.hpp"
#include "nn/tools/tools.hpp"

namespace canopy::nn::quantize {

// ---- Frames of a dataset (docs/dataset.md) -----------------------------------------------
// Opens DIR/dataset.json and its label table; frames are read on demand. A folder with no
// manifest but *.ppm files is accepted too (calibration images without labels, sorted by name).
class FrameSource {
 public:
  // Returns false with `error` naming the file/row at fault. expect_h/w: the preset's input.
  bool open(const std::string& dir, int expect_h, int expect_w, std::string& error);
  std::size_t size() const { return entries_.size(); }
  bool has_labels() const { return has_labels_; }
  // Row i's image (BGR HWC). False with `error` on a missing/short/bad file.
  bool load(std::size_t i, tools::Image& out, std::string& error) const;
  // Row i's label (x, y, z, qw, qx, qy, qz); only when has_labels().
  const Outputs& label(std::size_t i) const { return entries_[i].label; }
  std::string name(std::size_t i) const;

 private:
  struct Entry {
    int64_t frame = 0;
    std::string file;  // ppm/bgr kinds
    Outputs label{};
  };
  std::string dir_;
  std::string frames_path_;
  std::string kind_;  // "ppm", "bgr", "packed"
  int h_ = 0;
  int w_ = 0;
  bool has_labels_ = false;
  std::vector<Entry> entries_;
};

// `count` row indices spread evenly over [0, size) (all rows when count >= size).
std::vector<std::size_t> spread_rows(std::size_t size, std::size_t count);

// ---- Models --------------------------------------------------------------------------------
// Copies a decoded float32 model into an owned FloatModel (the input of quantize_model).
tools::FloatModel float_model_from_view(const format::ModelView& view);

// Reads and validates a model file of either preset; `kind` is the kind wanted.
struct LoadedModel {
  tools::AlignedBytes bytes;
  format::ModelView view;
};
bool load_model(const std::string& path, format::ModelKind kind, LoadedModel& out,
                std::string& error);

// ---- Calibration ---------------------------------------------------------------------------
struct CalibrationOptions {
  // 0: plain min/max. Otherwise P in [50, 100): each tensor's range is the (100-P)th..Pth
  // percentile of all its values over the calibration frames (two passes over the frames).
  double percentile = 0.0;
  // Frames (spread evenly over the calibration rows) on which every layer's input second
  // moments are collected for error-minimising weight rounding; 0: none.
  std::size_t input_stats_frames = 0;
  // Layers with more weights per output channel than this get no input statistics (their
  // depth x depth matrix would not fit: the paper preset's fc1 has depth 43,264).
  int max_stats_depth = 4096;
  std::function<void(std::size_t done, std::size_t total, int pass)> progress;  // optional
};

// Statistics of one layer's input vectors (conv: every 3x3xCin patch; dense: the input):
// the sum of x and of x x^T (depth x depth, row-major) over `count` vectors.
struct InputStats {
  int depth = 0;
  uint64_t count = 0;
  std::vector<double> sum;
  std::vector<double> sum_outer;
};

struct CalibrationResult {
  tools::ActivationRanges ranges;  // widened to include 0 later by activation_quant
  tools::ActivationRanges observed_min_max;  // plain min/max, for the report
  // Mean of every element of every layer output (float reference), per tower and layer
  // (heads excluded), and how often each pixel value occurred per BGR channel: the expected
  // inputs bias correction needs.
  std::array<std::array<std::vector<double>, kLayersPerTower - 1>, kTowerCount> out_mean;
  // Largest value of each output channel of every layer (heads excluded), plain min/max.
  std::array<std::array<std::vector<float>, kLayersPerTower - 1>, kTowerCount> channel_max;
  std::array<std::array<uint64_t, 256>, kInputChannels> pixel_histogram{};
  // Per tower and layer (heads included), when input_stats_frames > 0 and the layer's depth
  // is at most max_stats_depth; count 0 otherwise.
  std::array<std::array<InputStats, kLayersPerTower>, kTowerCount> input_stats{};
  std::size_t input_stats_frame_count = 0;
  std::size_t frames = 0;
  double percentile = 0.0;  // the option the ranges were taken with
};

// Runs the float reference over `rows` of `frames` and records ranges. The input tensor's
// range is the full pixel range (0 - mean .. 255 - mean), not calibrated: every pixel value
// then has its own int8 level and no camera frame can saturate the input.
bool calibrate(const LoadedModel& float_model, const FrameSource& frames,
               const std::vector<std::size_t>& rows, const CalibrationOptions& opt,
               CalibrationResult& out, std::string& error);

// ---- int8 model ----------------------------------------------------------------------------
// quantize_model (nn/tools, DESIGN §7) and then, with `bias_correction`, each int32 bias
// recomputed so the layer's expected output over the calibration frames is unchanged by
// weight rounding (and, for conv1, by the input's rounding): with E[x] the calibration mean
// of the layer's input, b' = b - sum_k (s_w[c] q_w[c,k] - w[c,k]) E[x_k] (Nagel et al. 2019,
// "bias correction"). Fails, naming the layer and channel, when a bias does not fit int32.
//
// Weight rounding: `nearest` rounds every weight to its nearest level (DESIGN §7). `gptq`
// keeps the same per-channel scales (max|w|/127) and int8 range but chooses the levels so
// that the layer's output error over the calibration inputs is small: weights are rounded one
// input at a time (largest input energy first) and the error each rounding makes is pushed
// onto the not yet rounded weights of the same output channel through the inverse of the
// input covariance (Frantar et al. 2023, "GPTQ", after Hassibi & Stork's optimal brain
// surgeon). The covariance is centred when bias correction is on (the mean error is then
// removed by the bias), raw otherwise; layers without input statistics are rounded to nearest.
//
// Range equalisation (equalize_max > 0): before quantising, every ReLU layer's output channel c
// is scaled by a_c = min(R / r_c, equalize_max), with r_c the channel's calibrated max and R
// the tensor's, and the next layer's weights on that channel by 1 / a_c. ReLU and max-pool
// commute with a positive per-channel scale, so the float function is unchanged (Nagel et al.
// 2019, "cross-layer equalisation"), but every channel now spans the tensor's int8 range and
// its activation rounding costs a_c times less. The calibration statistics are rescaled with
// the model; needs min/max ranges (not --percentile).
enum class WeightRounding { nearest, gptq };
struct QuantizeOptions {
  bool bias_correction = true;
  WeightRounding rounding = WeightRounding::nearest;
  double damping = 0.01;  // added to the covariance diagonal, times its mean
  double equalize_max = 0.0;  // 0: off
  bool equalize_last = true;  // false: fc3 (the heads' input) keeps its scale
  // Every activation range's max is multiplied by this (after equalisation) before the scales
  // are set: room above the calibrated max for frames that go past it, paid for with a
  // coarser step. 1: the calibrated range.
  double headroom = 1.0;
};
// The per-channel factors a_c of range equalisation ([tower][layer][channel], layers 0..5).
using EqualizationScales = std::array<std::array<std::vector<double>, kLayersPerTower - 1>, kTowerCount>;
EqualizationScales equalization_scales(const CalibrationResult& cal, double equalize_max);
// Applies the scales to a float model and to calibration statistics taken on the unscaled model.
void apply_equalization(const EqualizationScales& a, tools::FloatModel& fm, CalibrationResult& cal);
bool quantize_int8(const tools::FloatModel& fm, const CalibrationResult& cal,
                   const QuantizeOptions& opt, tools::Int8Model& out, std::string& error);
// As above, and what was used: the float model the int8 one was quantised from (equalised:
// the same function with other weights, for layer-by-layer comparisons) and the activation
// ranges the scales were set from (equalised, with headroom).
struct QuantizeUsed {
  tools::FloatModel float_model;
  tools::ActivationRanges ranges;
};
bool quantize_int8(const tools::FloatModel& fm, const CalibrationResult& cal,
                   const QuantizeOptions& opt, tools::Int8Model& out, QuantizeUsed& used,
                   std::string& error);
bool quantize_int8(const tools::FloatModel& fm, const CalibrationResult& cal,
                   bool bias_correction, tools::Int8Model& out, std::string& error);

// ---- int8 vs float -------------------------------------------------------------------------
struct OutputStats {
  float float_min = 0.0f;   // float model's output over the frames
  float float_max = 0.0f;
  double max_abs_err = 0.0; // |int8 - float|
  double mean_abs_err = 0.0;
  double p99_abs_err = 0.0;       // 99th percentile of |int8 - float| over the frames
  double label_mae_float = 0.0;  // vs labels (when the frames have them)
  double label_mae_int8 = 0.0;
  double range() const { return static_cast<double>(float_max) - static_cast<double>(float_min); }
  double percent_of_range(double e) const { return range() > 0.0 ? 100.0 * e / range() : 0.0; }
  double max_err_percent_of_range() const { return percent_of_range(max_abs_err); }
};
struct CompareResult {
  std::array<OutputStats, kOutputCount> out{};
  std::size_t frames = 0;
  bool labels = false;
  // Per compared frame (in `rows` order): both models' outputs, for finding the worst frames.
  std::vector<std::size_t> rows;
  std::vector<Outputs> float_out;
  std::vector<Outputs> int8_out;
};
bool compare(const LoadedModel& float_model, const LoadedModel& int8_model,
             const FrameSource& frames, const std::vector<std::size_t>& rows,
             CompareResult& out, std::string& error);
std::string compare_json(const CompareResult& r);
std::string compare_table(const CompareResult& r);
// CSV, one line per frame: row, name, the seven float outputs, the seven int8 outputs and the
// seven errors as % of each output's float range over all the frames.
std::string compare_per_frame_csv(const CompareResult& r, const FrameSource& frames);

}  // namespace canopy::nn::quantize
