// Optimised int8 engine as a resumable job: start() checks the frame and rewinds, step() runs
// units in order: the frame's quantisation (in start() itself when the kernel family's
// input_rows_per_unit() is 0, else that many rows per unit), then tower 0 layers 0..6, then
// tower 1 (one part of a pooled conv row -- the family decides how many parts a row has --, a
// part of a dense layer's input widening, or a block of dense outputs). Fused plan
// (plan.hpp): layer l writes slot A when l is even, B when odd.
#include <cstddef>
#include <cstring>

#include "nn/engine/engine.hpp"
#include "nn/engine/engine_internal.hpp"
#include "nn/engine/optimised/optimised_ops.hpp"

namespace canopy::nn {
namespace {
// Dense outputs per unit (the dense kernels' row block): f405 fc1 then costs 9,216 MACs,
// about the Cortex-M4 conv parts' 8,192.
constexpr int kDenseBlock = 4;
constexpr uint64_t kMaxBatchUnits = 1u << 20;  // more than any layer has

// Units widening a dense layer's input (the family's part size; 0: one).
int widen_parts(const LayerSpec& s) {
  const int pe = opt::widen_part_elements();
  return pe > 0 ? (s.depth + pe - 1) / pe : 1;
}

int units_of(const LayerSpec& s) {
  if (s.kind == LayerKind::conv_relu_pool) return s.out.h * opt::conv_row_parts(s);
  // Dense layers and heads: the input widening's parts, then the blocks of outputs.
  if (s.kind == LayerKind::head) return widen_parts(s) + 1;
  return widen_parts(s) + (s.out_channels + kDenseBlock - 1) / kDenseBlock;
}

// input[i] = lut[bgr[i]], four pixels per word load and store.
void quantize_input(const int8_t* lut, const uint8_t* bgr, int64_t n, int8_t* input) {
  int64_t i = 0;
  for (; i + 4 <= n; i += 4) {
    uint32_t v;
    std::memcpy(&v, bgr + i, sizeof v);
    // Inlined by hand-picked attribute: at -Os (the F405 image) GCC otherwise calls it four
    // times per word, ~4x the instructions (docs/boards.md).
    const auto q = [&](int byte) __attribute__((always_inline)) {
      return uint32_t{static_cast<uint8_t>(lut[(v >> (8 * byte)) & 0xFFu])} << (8 * byte);
    };
    const uint32_t o = q(0) | q(1) | q(2) | q(3);
    std::memcpy(input + i, &o, sizeof o);
  }
  for (; i < n; ++i) input[i] = lut[bgr[i]];
}

uint64_t unit_macs(const LayerSpec& s) {
  if (s.kind == LayerKind::conv_relu_pool) return static_cast<uint64_t>(opt::conv_part_macs(s));
  const int n = s.kind == LayerKind::head ? s.out_channels
                                          : (s.out_channels < kDenseBlock ? s.out_channels : kDenseBlock);
  return static_cast<uint64_t>(n) * static_cast<uint64_t>(s.depth);
}
}  // namespace

const char* Int8Engine::kernels() { return opt::kernel_name(); }

Status<EngineError> Int8Engine::prepare(const format::ModelView& model, std::span<std::byte> arena) {
  model_ = nullptr;
  active_ = false;
  if (model.kind != format::ModelKind::int8 || model.preset == nullptr) {
    return engine_fail(EngineErrorCode::wrong_kind, "int8 engine needs an int8 model");
  }
  const ArenaPlan plan = plan_fused_int8(*model.preset);
  if (auto s = check_arena(arena, plan.total); !s) return s;
  if (auto s = prepare_int8(model, arena.subspan(plan.quant.offset, plan.quant.bytes), prep_); !s) {
    return s;
  }
  for (int t = 0; t < kTowerCount; ++t) {
    for (int l = 0; l < kLayersPerTower; ++l) {
      const LayerSpec s = layer_spec(*model.preset, t, l);
      const int row_parts = s.kind == LayerKind::conv_relu_pool ? opt::conv_row_parts(s) : 1;
      const int wparts = s.kind == LayerKind::conv_relu_pool ? 0 : widen_parts(s);
      jobs_[static_cast<std::size_t>(t)][static_cast<std::size_t>(l)] = {s, units_of(s), row_parts,
                                                                        wparts, unit_macs(s)};
    }
  }
  const int rows = opt::input_rows_per_unit();
  const int h = input_shape(*model.preset).h;
  input_units_ = rows > 0 ? (h + rows - 1) / rows : 0;
  input_unit_ = input_units_;
  model_ = &model;
  arena_ = arena;
  plan_ = plan;
  input_unit_macs_ = max_unit_macs();   // a quantisation unit is charged as the largest
  return {};
}

uint64_t Int8Engine::max_unit_macs() const {
  if (model_ == nullptr) return 0;
  uint64_t m = 0;
  for (int t = 0; t < kTowerCount; ++t)
    for (int l = 0; l < kLayersPerTower; ++l) {
      const uint64_t u = jobs_[static_cast<std::size_t>(t)][static_cast<std::size_t>(l)].unit_macs;
      m = u > m ? u : m;
    }
  return m;
}

Status<EngineError> Int8Engine::start(const ImageView& image) {
  active_ = false;
  if (model_ == nullptr) return engine_fail(EngineErrorCode::not_prepared, "prepare() first");
  const Preset& p = *model_->preset;
  if (auto s = check_image(p, image); !s) return s;
  image_ = image.bgr;
  input_unit_ = 0;
  if (input_units_ == 0) quantize_rows(1);   // the whole frame, here
  tower_ = 0;
  layer_ = 0;
  unit_ = 0;
  active_ = true;
  return {};
}

void Int8Engine::quantize_rows(int units) {
  const Shape3 in = input_shape(*model_->preset);
  const int rows = input_units_ > 0 ? opt::input_rows_per_unit() : in.h;
  const int row_bytes = in.w * in.c;
  const int first = input_unit_ * rows;
  const int end = first + units * rows < in.h ? first + units * rows : in.h;
  int8_t* input = region_ptr<int8_t>(arena_, plan_.input);
  const std::ptrdiff_t at = static_cast<std::ptrdiff_t>(first) * row_bytes;
  quantize_input(prep_.input_lut, image_ + at, static_cast<int64_t>(end - first) * row_bytes, input + at);
  input_unit_ += input_units_ > 0 ? units : 0;
  if (end == in.h && observer_ != nullptr) {
    observer_(observer_ctx_, {-1, -1, "out", input, 1, in, prep_.input_scale, prep_.input_zp});
  }
}

uint64_t Int8Engine::next_unit_macs() const {
  if (input_unit_ < input_units_) return input_unit_macs_;
  return jobs_[static_cast<std::size_t>(tower_)][static_cast<std::size_t>(layer_)].unit_macs;
}

int Int8Engine::do_units(int count, uint64_t& macs) {
  if (input_unit_ < input_units_) {  // the frame's quantisation, before the first layer
    const int n = count < input_units_ - input_unit_ ? count : input_units_ - input_unit_;
    quantize_rows(n);
    return n;
  }
  const ArenaPlan& plan = plan_;
  const LayerJob& job = jobs_[static_cast<std::size_t>(tower_)][static_cast<std::size_t>(layer_)];
  const LayerSpec& s = job.spec;
  const Int8Layer& L = prep_.layers[static_cast<std::size_t>(tower_)][static_cast<std::size_t>(layer_)];
  int8_t* slot_a = region_ptr<int8_t>(arena_, plan.slot_a);
  int8_t* slot_b = region_ptr<int8_t>(arena_, plan.slot_b);
  const int8_t* in = layer_ == 0 ? region_ptr<int8_t>(arena_, plan.input)
                                 : ((layer_ - 1) % 2 == 0 ? slot_a : slot_b);
  int8_t* out = layer_ % 2 == 0 ? slot_a : slot_b;
  std::byte* scratch = arena_.data() + plan.scratch.offset;
  const opt::Requant q{L.bias, L.multiplier, L.shift, L.output_zp, L.act_min, L.act_max};

  int done = 0;
  if (s.kind == LayerKind::conv_relu_pool) {
    const int part = unit_ % job.row_parts;
    done = count < job.row_parts - part ? count : job.row_parts - part;  // within one row
    macs += static_cast<uint64_t>(opt::conv_pool_row_optimised_int8(
        s, in, L.input_zp, L.weight, q, unit_ / job.row_parts, part, done, scratch, out));
  } else {
    auto* x = reinterpret_cast<int16_t*>(scratch);
    done = 0;
    // The widened input, kept in scratch for the layer's blocks, in job.widen_parts parts.
    const int pe = opt::widen_part_elements();
    for (; unit_ + done < job.widen_parts && done < count; ++done) {
      const int b = pe > 0 ? (unit_ + done) * pe : 0;
      const int e = pe > 0 && b + pe < s.depth ? b + pe : s.depth;
      opt::widen_sub_int8(in + b, e - b, L.input_zp, x + b);
    }
    const int rest = job.units - unit_ - done;
    const int blocks = count - done < rest ? count - done : rest;
    const int first = unit_ + done - job.widen_parts;  // block index
    if (blocks > 0 && s.kind == LayerKind::head) {
      int32_t acc[kOutputCount];
      float o[kOutputCount];
      macs += static_cast<uint64_t>(opt::head_optimised_int8(x, s.depth, L.weight, L.bias,
                                                             s.out_channels, acc));
      if (observer_ != nullptr) {
        observer_(observer_ctx_, {tower_, layer_, "acc", acc, 2, s.out, 0.0f, 0});
      }
      dequantize_heads(L, s.out_channels, acc, o);
      for (int h = 0; h < s.out_channels; ++h) {
        outputs_[static_cast<std::size_t>(kTowerFirstOutput[static_cast<std::size_t>(tower_)] + h)] = o[h];
      }
    } else if (blocks > 0) {
      const int b = first * kDenseBlock;
      const int e = b + blocks * kDenseBlock < s.out_channels ? b + blocks * kDenseBlock : s.out_channels;
      macs += static_cast<uint64_t>(opt::fully_connected_optimised_int8(x, s.depth, L.weight, q, b, e, out));
    }
    done += blocks > 0 ? blocks : 0;
  }
  // Advance the cursor.
  unit_ += done;
  if (unit_ >= job.units) {
    if (observer_ != nullptr && s.kind != LayerKind::head) {
      observer_(observer_ctx_, {tower_, layer_, "out", out, 1, s.out, L.output_scale, L.output_zp});
    }
    unit_ = 0;
    if (++layer_ >= kLayersPerTower) {
      layer_ = 0;
      if (++tower_ >= kTowerCount) active_ = false;
    }
  }
  return done;
}

Expected<StepResult, EngineError> Int8Engine::step(uint64_t budget_macs) {
  if (model_ == nullptr) return engine_fail(EngineErrorCode::not_prepared, "prepare() first");
  if (!active_) return engine_fail(EngineErrorCode::not_started, "step() without start()");
  // Units while the budget allows (at least one). The budget is spent at each layer's largest
  // unit per unit (an im2col part, which does no MACs, costs a part too), and the kernels get
  // the units that fit a batch at a time.
  uint64_t macs = 0;
  uint64_t spent = 0;
  do {
    const uint64_t per = next_unit_macs();
    const uint64_t room = budget_macs > spent ? (budget_macs - spent) / (per > 0 ? per : 1) : 0;
    const int count = room < 1 ? 1 : (room > kMaxBatchUnits ? kMaxBatchUnits : static_cast<int>(room));
    spent += static_cast<uint64_t>(do_units(count, macs)) * per;
    if (!active_) break;
    if (spent + next_unit_macs() > budget_macs) break;
  } while (true);
  return StepResult{!active_, macs};
}

Status<EngineError> Int8Engine::run(const ImageView& image, Outputs& out) {
  if (auto s = start(image); !s) return s;
  while (true) {
    auto r = step(UINT64_MAX);
    if (!r) return unexpected(r.error());
    if (r->done) break;
  }
  out = outputs_;
  return {};
}

}  // namespace canopy::nn
