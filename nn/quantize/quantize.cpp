// Calibration, dataset frames and the int8-vs-float comparison behind mtrl-quantize.
#include "nn/quantize/quantize.hpp"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <memory>
#include <nlohmann/json.hpp>
#include <sstream>

#include <Eigen/Cholesky>
#include <Eigen/Core>

namespace canopy::nn::quantize {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

constexpr const char* kDatasetFormat = "canopy-mtrl-dataset";
constexpr int kDatasetVersion = 1;
constexpr std::size_t kHistogramBins = 4096;
constexpr float kPixelMax = 255.0f;
constexpr int kWeightMax = 127;  // DESIGN §7: int8 weights in [-127, 127]
constexpr std::array<const char*, kOutputCount> kLabelColumns = {"x", "y", "z", "qw", "qx", "qy", "qz"};

std::string trim(const std::string& s) {
  const auto b = s.find_first_not_of(" \t\r\n");
  if (b == std::string::npos) return "";
  const auto e = s.find_last_not_of(" \t\r\n");
  return s.substr(b, e - b + 1);
}

std::vector<std::string> split_csv(const std::string& line) {
  std::vector<std::string> out;
  std::string cur;
  for (char c : line) {
    if (c == ',') {
      out.push_back(trim(cur));
      cur.clear();
    } else {
      cur += c;
    }
  }
  out.push_back(trim(cur));
  return out;
}

bool parse_int64(const std::string& s, int64_t& v) {
  if (s.empty()) return false;
  char* end = nullptr;
  errno = 0;
  const long long x = std::strtoll(s.c_str(), &end, 10);
  if (errno != 0 || end == s.c_str() || *end != '\0') return false;
  v = x;
  return true;
}

bool parse_float(const std::string& s, float& v) {
  if (s.empty()) return false;
  char* end = nullptr;
  const double x = std::strtod(s.c_str(), &end);
  if (end == s.c_str() || *end != '\0' || !std::isfinite(x)) return false;
  v = static_cast<float>(x);
  return true;
}

bool safe_relative(const std::string& p) {
  if (p.empty() || p[0] == '/') return false;
  for (const auto& part : fs::path(p)) {
    if (part == "..") return false;
  }
  return true;
}

// Sum of x and x x^T of one layer's input vectors; rows are buffered and folded in with one
// matrix product per block.
constexpr std::size_t kStatsBufferFloats = std::size_t{1} << 21;  // 8 MB of pending rows
class StatsAcc {
 public:
  using RowMatrix = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  void init(int depth) {
    depth_ = depth;
    const auto d = static_cast<Eigen::Index>(depth);
    const auto rows = static_cast<Eigen::Index>(std::max<std::size_t>(256, kStatsBufferFloats / static_cast<std::size_t>(depth)));
    buf_.resize(rows, d);
    outer_ = Eigen::MatrixXd::Zero(d, d);
    sum_ = Eigen::VectorXd::Zero(d);
    pending_ = 0;
    count_ = 0;
  }
  bool active() const { return depth_ > 0; }
  float* next_row() {
    if (pending_ == buf_.rows()) flush();
    return buf_.data() + pending_++ * buf_.cols();
  }
  void flush() {
    if (pending_ == 0) return;
    const auto b = buf_.topRows(pending_);
    outer_.noalias() += (b.transpose() * b).cast<double>();
    sum_ += b.colwise().sum().transpose().cast<double>();
    count_ += static_cast<uint64_t>(pending_);
    pending_ = 0;
  }
  InputStats result() {
    flush();
    InputStats st;
    st.depth = depth_;
    st.count = count_;
    st.sum.assign(sum_.data(), sum_.data() + sum_.size());
    st.sum_outer.resize(static_cast<std::size_t>(outer_.size()));
    Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
        st.sum_outer.data(), outer_.rows(), outer_.cols()) = outer_;
    return st;
  }
  // Every 3x3 patch of an HWC tensor (valid positions), in the OHWI weight order.
  void add_patches(const float* x, Shape3 s) {
    for (int y = 0; y + kKernelSize <= s.h; ++y) {
      for (int xx = 0; xx + kKernelSize <= s.w; ++xx) {
        float* row = next_row();
        for (int ky = 0; ky < kKernelSize; ++ky) {
          const float* src = x + (static_cast<int64_t>(y + ky) * s.w + xx) * s.c;
          std::copy(src, src + kKernelSize * s.c, row + ky * kKernelSize * s.c);
        }
      }
    }
  }
  void add_vector(const float* x) { std::copy(x, x + depth_, next_row()); }

 private:
  int depth_ = 0;
  RowMatrix buf_;
  Eigen::Index pending_ = 0;
  Eigen::MatrixXd outer_;
  Eigen::VectorXd sum_;
  uint64_t count_ = 0;
};

// Observer context: accumulates min/max (pass 0) or histograms (pass 1) per layer output.
struct Recorder {
  bool stats_frame = false;  // this frame's layer inputs go into `stats`
  const Preset* preset = nullptr;
  std::array<std::array<StatsAcc, kLayersPerTower>, kTowerCount> stats;
  int pass = 0;
  std::array<std::array<tools::Range, kLayersPerTower - 1>, kTowerCount> mm{};
  std::array<std::array<bool, kLayersPerTower - 1>, kTowerCount> seen{};
  std::array<std::array<std::vector<uint64_t>, kLayersPerTower - 1>, kTowerCount> hist;
  std::array<std::array<uint64_t, kLayersPerTower - 1>, kTowerCount> count{};
  std::array<std::array<std::vector<double>, kLayersPerTower - 1>, kTowerCount> sum;
  std::array<std::array<std::vector<float>, kLayersPerTower - 1>, kTowerCount> chmax;

  static void observe(void* ctx, const LayerObservation& o) {
    auto* r = static_cast<Recorder*>(ctx);
    if (o.tower < 0 || o.layer < 0 || o.layer >= kLayersPerTower - 1) return;  // input, heads
    if (o.dtype != 0 || std::strcmp(o.stage, "out") != 0) return;
    const auto t = static_cast<std::size_t>(o.tower);
    const auto l = static_cast<std::size_t>(o.layer);
    const float* v = static_cast<const float*>(o.data);
    const auto n = static_cast<std::size_t>(o.shape.count());
    if (r->pass == 0 && r->stats_frame) {
      StatsAcc& next = r->stats[t][l + 1];  // this output is layer l+1's input
      if (next.active()) {
        if (layer_spec(*r->preset, o.tower, o.layer + 1).kind == LayerKind::conv_relu_pool) {
          next.add_patches(v, o.shape);
        } else {
          next.add_vector(v);
        }
      }
    }
    if (r->pass == 0) {
      tools::Range& m = r->mm[t][l];
      float lo = r->seen[t][l] ? m.min : std::numeric_limits<float>::infinity();
      float hi = r->seen[t][l] ? m.max : -std::numeric_limits<float>::infinity();
      for (std::size_t i = 0; i < n; ++i) {
        lo = std::min(lo, v[i]);
        hi = std::max(hi, v[i]);
      }
      m.min = lo;
      m.max = hi;
      r->seen[t][l] = true;
      auto& acc = r->sum[t][l];
      if (acc.size() != n) acc.assign(n, 0.0);
      for (std::size_t i = 0; i < n; ++i) acc[i] += static_cast<double>(v[i]);
      auto& cm = r->chmax[t][l];
      const auto nc = static_cast<std::size_t>(o.shape.c);
      if (cm.size() != nc) cm.assign(nc, -std::numeric_limits<float>::infinity());
      for (std::size_t i = 0; i < n; ++i) cm[i % nc] = std::max(cm[i % nc], v[i]);
    } else {
      const tools::Range& m = r->mm[t][l];
      auto& h = r->hist[t][l];
      const double width = static_cast<double>(m.max) - static_cast<double>(m.min);
      for (std::size_t i = 0; i < n; ++i) {
        std::size_t b = 0;
        if (width > 0) {
          const double f = (static_cast<double>(v[i]) - m.min) / width * kHistogramBins;
          b = static_cast<std::size_t>(std::clamp(f, 0.0, static_cast<double>(kHistogramBins - 1)));
        }
        ++h[b];
      }
      r->count[t][l] += n;
    }
  }
};

tools::Range percentile_range(const std::vector<uint64_t>& h, uint64_t total, tools::Range mm,
                              double p) {
  const double width = static_cast<double>(mm.max) - static_cast<double>(mm.min);
  if (width <= 0 || total == 0) return mm;
  const double bin = width / kHistogramBins;
  const auto lo_count = static_cast<uint64_t>(std::floor((1.0 - p / 100.0) * static_cast<double>(total)));
  const auto hi_count = static_cast<uint64_t>(std::ceil(p / 100.0 * static_cast<double>(total)));
  tools::Range r = mm;
  uint64_t cum = 0;
  bool lo_set = false;
  for (std::size_t b = 0; b < h.size(); ++b) {
    cum += h[b];
    if (!lo_set && cum > lo_count) {
      r.min = static_cast<float>(mm.min + bin * static_cast<double>(b));
      lo_set = true;
    }
    if (cum >= hi_count) {
      r.max = static_cast<float>(mm.min + bin * static_cast<double>(b + 1));
      break;
    }
  }
  r.min = std::max(r.min, mm.min);
  r.max = std::min(r.max, mm.max);
  return r;
}

}  // namespace

// ---- FrameSource ---------------------------------------------------------------------------

bool FrameSource::open(const std::string& dir, int expect_h, int expect_w, std::string& error) {
  dir_ = dir;
  h_ = expect_h;
  w_ = expect_w;
  entries_.clear();
  has_labels_ = false;
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) {
    error = "'" + dir + "': not a directory";
    return false;
  }
  const fs::path man_path = fs::path(dir) / "dataset.json";
  if (!fs::exists(man_path, ec)) {
    // A plain folder of PPM calibration images.
    kind_ = "ppm";
    frames_path_ = dir;
    std::vector<std::string> names;
    for (const auto& e : fs::directory_iterator(dir, ec)) {
      if (e.is_regular_file() && e.path().extension() == ".ppm") names.push_back(e.path().filename().string());
    }
    std::sort(names.begin(), names.end());
    if (names.empty()) {
      error = "'" + dir + "': no dataset.json and no .ppm files";
      return false;
    }
    int64_t k = 0;
    for (const auto& n : names) entries_.push_back(Entry{k++, n, {}});
    return true;
  }
  json man;
  {
    std::ifstream f(man_path);
    try {
      man = json::parse(f);
    } catch (const json::exception& e) {
      error = man_path.string() + ": not valid JSON (" + e.what() + ")";
      return false;
    }
  }
  const std::string mp = man_path.string();
  if (!man.is_object() || man.value("format", std::string()) != kDatasetFormat) {
    error = mp + ": \"format\" is not \"" + kDatasetFormat + "\"";
    return false;
  }
  if (!man.contains("version") || !man["version"].is_number_integer() || man["version"].get<int>() != kDatasetVersion) {
    error = mp + ": \"version\" must be " + std::to_string(kDatasetVersion);
    return false;
  }
  if (!man.contains("width") || !man["width"].is_number_integer() || !man.contains("height") ||
      !man["height"].is_number_integer()) {
    error = mp + ": \"width\"/\"height\" missing or not integers";
    return false;
  }
  const int w = man["width"].get<int>();
  const int h = man["height"].get<int>();
  if (w != expect_w || h != expect_h) {
    error = mp + ": frames are " + std::to_string(w) + "x" + std::to_string(h) + ", the model's preset takes " +
            std::to_string(expect_w) + "x" + std::to_string(expect_h);
    return false;
  }
  if (!man.contains("frames") || !man["frames"].is_object() || !man["frames"].contains("kind") ||
      !man["frames"]["kind"].is_string() || !man["frames"].contains("path") || !man["frames"]["path"].is_string()) {
    error = mp + ": \"frames\" must be {\"kind\": ..., \"path\": ...}";
    return false;
  }
  kind_ = man["frames"]["kind"].get<std::string>();
  if (kind_ != "ppm" && kind_ != "bgr" && kind_ != "packed") {
    error = mp + ": frames.kind \"" + kind_ + "\" is not ppm, bgr or packed";
    return false;
  }
  const std::string fp = man["frames"]["path"].get<std::string>();
  if (!safe_relative(fp)) {
    error = mp + ": frames.path \"" + fp + "\" must be relative, inside the dataset";
    return false;
  }
  frames_path_ = (fs::path(dir) / fp).string();
  if (!man.contains("labels") || !man["labels"].is_string()) {
    error = mp + ": \"labels\" missing";
    return false;
  }
  const std::string lname = man["labels"].get<std::string>();
  if (!safe_relative(lname)) {
    error = mp + ": labels \"" + lname + "\" must be relative, inside the dataset";
    return false;
  }
  const std::string lpath = (fs::path(dir) / lname).string();
  const bool need_file = kind_ != "packed";
  if (lname.size() > 4 && lname.substr(lname.size() - 4) == ".csv") {
    std::ifstream f(lpath);
    if (!f) {
      error = lpath + ": cannot open label file";
      return false;
    }
    std::string line;
    if (!std::getline(f, line)) {
      error = lpath + ": empty (no header line)";
      return false;
    }
    const auto header = split_csv(line);
    auto col = [&](const std::string& name) -> int {
      for (std::size_t i = 0; i < header.size(); ++i)
        if (header[i] == name) return static_cast<int>(i);
      return -1;
    };
    const int c_frame = col("frame");
    const int c_file = col("file");
    std::array<int, kOutputCount> c_lab{};
    bool labels_ok = true;
    for (std::size_t j = 0; j < kOutputCount; ++j) {
      c_lab[j] = col(kLabelColumns[j]);
      labels_ok = labels_ok && c_lab[j] >= 0;
    }
    if (c_frame < 0 || (need_file && c_file < 0)) {
      error = lpath + " line 1: header lacks \"frame\"" + std::string(need_file ? " or \"file\"" : "");
      return false;
    }
    has_labels_ = labels_ok;
    int lineno = 1;
    while (std::getline(f, line)) {
      ++lineno;
      if (trim(line).empty()) continue;
      const auto v = split_csv(line);
      const std::string where = lpath + " line " + std::to_string(lineno);
      if (v.size() != header.size()) {
        error = where + ": " + std::to_string(v.size()) + " fields, header has " + std::to_string(header.size());
        return false;
      }
      Entry e;
      if (!parse_int64(v[static_cast<std::size_t>(c_frame)], e.frame) || e.frame < 0) {
        error = where + ": frame \"" + v[static_cast<std::size_t>(c_frame)] + "\" is not a non-negative integer";
        return false;
      }
      if (need_file) {
        e.file = v[static_cast<std::size_t>(c_file)];
        if (!safe_relative(e.file)) {
          error = where + ": file \"" + e.file + "\" must be a plain path inside the frames folder";
          return false;
        }
      }
      if (has_labels_) {
        for (std::size_t j = 0; j < kOutputCount; ++j) {
          if (!parse_float(v[static_cast<std::size_t>(c_lab[j])], e.label[j])) {
            error = where + ": " + kLabelColumns[j] + " \"" + v[static_cast<std::size_t>(c_lab[j])] + "\" is not a finite number";
            return false;
          }
        }
      }
      entries_.push_back(std::move(e));
    }
  } else if (lname.size() > 5 && lname.substr(lname.size() - 5) == ".json") {
    json rows;
    {
      std::ifstream f(lpath);
      if (!f) {
        error = lpath + ": cannot open label file";
        return false;
      }
      try {
        rows = json::parse(f);
      } catch (const json::exception& e) {
        error = lpath + ": not valid JSON (" + e.what() + ")";
        return false;
      }
    }
    if (!rows.is_array()) {
      error = lpath + ": top level must be an array of row objects";
      return false;
    }
    has_labels_ = true;
    for (std::size_t i = 0; i < rows.size(); ++i) {
      const json& r = rows[i];
      const std::string where = lpath + " row " + std::to_string(i);
      Entry e;
      if (!r.is_object() || !r.contains("frame") || !r["frame"].is_number_integer() || r["frame"].get<int64_t>() < 0) {
        error = where + ": \"frame\" missing or not a non-negative integer";
        return false;
      }
      e.frame = r["frame"].get<int64_t>();
      if (need_file) {
        if (!r.contains("file") || !r["file"].is_string() || !safe_relative(r["file"].get<std::string>())) {
          error = where + ": \"file\" missing or not a plain path inside the frames folder";
          return false;
        }
        e.file = r["file"].get<std::string>();
      }
      for (std::size_t j = 0; j < kOutputCount; ++j) {
        if (!r.contains(kLabelColumns[j]) || !r[kLabelColumns[j]].is_number() ||
            !std::isfinite(r[kLabelColumns[j]].get<double>())) {
          error = where + ": \"" + kLabelColumns[j] + "\" missing or not a finite number";
          return false;
        }
        e.label[j] = r[kLabelColumns[j]].get<float>();
      }
      entries_.push_back(std::move(e));
    }
  } else {
    error = mp + ": labels \"" + lname + "\" must end in .csv or .json";
    return false;
  }
  if (entries_.empty()) {
    error = lpath + ": no label rows";
    return false;
  }
  if (kind_ == "packed") {
    const auto size = fs::file_size(frames_path_, ec);
    if (ec) {
      error = frames_path_ + ": packed frame file missing";
      return false;
    }
    const auto fb = static_cast<std::uintmax_t>(h_) * static_cast<std::uintmax_t>(w_) * 3u;
    if (size % fb != 0) {
      error = frames_path_ + ": " + std::to_string(size) + " bytes is not a whole number of " +
              std::to_string(w_) + "x" + std::to_string(h_) + "x3 frames";
      return false;
    }
    for (const auto& e : entries_) {
      if (static_cast<std::uintmax_t>(e.frame) >= size / fb) {
        error = lpath + ": frame " + std::to_string(e.frame) + " but " + frames_path_ + " holds " +
                std::to_string(size / fb) + " frames";
        return false;
      }
    }
  }
  return true;
}

std::string FrameSource::name(std::size_t i) const {
  const Entry& e = entries_[i];
  if (kind_ == "packed") return frames_path_ + "[" + std::to_string(e.frame) + "]";
  return (fs::path(frames_path_) / e.file).string();
}

bool FrameSource::load(std::size_t i, tools::Image& out, std::string& error) const {
  const Entry& e = entries_[i];
  if (kind_ == "ppm") return tools::read_ppm(name(i), out, error, h_, w_);
  const std::size_t fb = static_cast<std::size_t>(h_) * static_cast<std::size_t>(w_) * 3u;
  out.h = h_;
  out.w = w_;
  out.bgr.assign(fb, 0);
  const std::string path = kind_ == "packed" ? frames_path_ : (fs::path(frames_path_) / e.file).string();
  std::ifstream f(path, std::ios::binary);
  if (!f) {
    error = "cannot open '" + path + "'";
    return false;
  }
  if (kind_ == "packed") f.seekg(static_cast<std::streamoff>(static_cast<std::size_t>(e.frame) * fb));
  f.read(reinterpret_cast<char*>(out.bgr.data()), static_cast<std::streamsize>(fb));
  if (static_cast<std::size_t>(f.gcount()) != fb) {
    error = name(i) + ": short frame (" + std::to_string(f.gcount()) + " of " + std::to_string(fb) + " bytes)";
    return false;
  }
  if (kind_ == "bgr" && f.peek() != std::char_traits<char>::eof()) {
    error = name(i) + ": raw BGR file longer than one " + std::to_string(w_) + "x" + std::to_string(h_) + "x3 frame";
    return false;
  }
  return true;
}

std::vector<std::size_t> spread_rows(std::size_t size, std::size_t count) {
  std::vector<std::size_t> rows;
  if (count >= size) {
    for (std::size_t i = 0; i < size; ++i) rows.push_back(i);
    return rows;
  }
  for (std::size_t i = 0; i < count; ++i) rows.push_back(i * size / count);
  return rows;
}

// ---- Models --------------------------------------------------------------------------------

tools::FloatModel float_model_from_view(const format::ModelView& view) {
  tools::FloatModel m;
  m.preset = view.preset;
  for (int t = 0; t < kTowerCount; ++t) {
    for (int l = 0; l < kLayersPerTower; ++l) {
      const auto ts = static_cast<std::size_t>(t);
      const auto ls = static_cast<std::size_t>(l);
      const LayerSpec s = layer_spec(*view.preset, t, l);
      const format::LayerTensors& lt = view.layers[ts][ls];
      m.weight[ts][ls].assign(lt.weight.f32(), lt.weight.f32() + s.weight_count());
      m.bias[ts][ls].assign(lt.bias.f32(), lt.bias.f32() + s.bias_count());
    }
  }
  return m;
}

bool load_model(const std::string& path, format::ModelKind kind, LoadedModel& out,
                std::string& error) {
  if (!tools::read_file(path, out.bytes, error)) return false;
  auto preset = format::peek_preset(out.bytes.span());
  if (!preset) {
    error = path + ": " + preset.error().what();
    return false;
  }
  auto r = format::decode(out.bytes.span(), **preset, kind);
  if (!r) {
    error = path + ": " + r.error().what();
    return false;
  }
  out.view = r.value();
  return true;
}

// ---- Calibration ---------------------------------------------------------------------------

bool calibrate(const LoadedModel& float_model, const FrameSource& frames,
               const std::vector<std::size_t>& rows, const CalibrationOptions& opt,
               CalibrationResult& out, std::string& error) {
  if (rows.empty()) {
    error = "no calibration frames";
    return false;
  }
  if (opt.percentile != 0.0 && !(opt.percentile >= 50.0 && opt.percentile < 100.0)) {
    error = "percentile must be in [50, 100) (or 0 for min/max)";
    return false;
  }
  const Preset& p = *float_model.view.preset;
  tools::AlignedBytes arena(FloatEngine::arena_bytes(p));
  FloatEngine eng;
  if (auto s = eng.prepare(float_model.view, arena.span()); !s) {
    error = std::string("float engine: ") + s.error().what();
    return false;
  }
  auto rec_ptr = std::make_unique<Recorder>();
  Recorder& rec = *rec_ptr;
  rec.preset = &p;
  std::vector<bool> stats_row(rows.size(), false);
  if (opt.input_stats_frames > 0) {
    for (std::size_t i : spread_rows(rows.size(), opt.input_stats_frames)) stats_row[i] = true;
    for (int t = 0; t < kTowerCount; ++t) {
      for (int l = 0; l < kLayersPerTower; ++l) {
        const int depth = layer_spec(p, t, l).depth;
        if (depth <= opt.max_stats_depth) rec.stats[static_cast<std::size_t>(t)][static_cast<std::size_t>(l)].init(depth);
      }
    }
  }
  std::vector<float> in_real;
  eng.set_observer(&Recorder::observe, &rec);
  const int passes = opt.percentile != 0.0 ? 2 : 1;
  tools::Image img;
  Outputs o{};
  out.pixel_histogram = {};
  out.input_stats_frame_count = 0;
  for (int pass = 0; pass < passes; ++pass) {
    rec.pass = pass;
    if (pass == 1) {
      for (auto& t : rec.hist)
        for (auto& h : t) h.assign(kHistogramBins, 0);
    }
    for (std::size_t i = 0; i < rows.size(); ++i) {
      if (!frames.load(rows[i], img, error)) return false;
      rec.stats_frame = pass == 0 && stats_row[i];
      if (pass == 0) {
        for (std::size_t k = 0; k < img.bgr.size(); ++k) ++out.pixel_histogram[k % kInputChannels][img.bgr[k]];
      }
      if (rec.stats_frame) {
        // conv1's input: the frame minus the model's mean, as the float engine sees it.
        in_real.resize(img.bgr.size());
        for (std::size_t k = 0; k < img.bgr.size(); ++k) in_real[k] = static_cast<float>(img.bgr[k]) - float_model.view.input_mean;
        for (std::size_t t = 0; t < kTowerCount; ++t) {
          if (rec.stats[t][0].active()) rec.stats[t][0].add_patches(in_real.data(), input_shape(p));
        }
        ++out.input_stats_frame_count;
      }
      if (auto s = eng.run(img.view(), o); !s) {
        error = frames.name(rows[i]) + ": float engine: " + s.error().what();
        return false;
      }
      for (float v : o) {
        if (!std::isfinite(v)) {
          error = frames.name(rows[i]) + ": float model produced a non-finite output";
          return false;
        }
      }
      if (opt.progress) opt.progress(i + 1, rows.size(), pass);
    }
  }
  out.frames = rows.size();
  out.percentile = opt.percentile;
  for (std::size_t t = 0; t < kTowerCount; ++t) {
    for (std::size_t l = 0; l < kLayersPerTower; ++l) {
      out.input_stats[t][l] = rec.stats[t][l].active() ? rec.stats[t][l].result() : InputStats{};
    }
  }
  for (std::size_t t = 0; t < kTowerCount; ++t) {
    for (std::size_t l = 0; l < kLayersPerTower - 1; ++l) {
      out.channel_max[t][l] = rec.chmax[t][l];
      out.out_mean[t][l] = rec.sum[t][l];
      for (double& v : out.out_mean[t][l]) v /= static_cast<double>(rows.size());
    }
  }
  const float mean = float_model.view.input_mean;
  out.ranges.input = tools::Range{0.0f - mean, kPixelMax - mean};
  out.observed_min_max = out.ranges;
  for (std::size_t t = 0; t < kTowerCount; ++t) {
    for (std::size_t l = 0; l < kLayersPerTower - 1; ++l) {
      if (!rec.seen[t][l]) {
        error = "float engine reported no output for " + std::string(kTowerPrefix[t]) + "." +
                std::string(kLayerNames[l]) + " (observer stage \"out\")";
        return false;
      }
      out.observed_min_max.layer[t][l] = rec.mm[t][l];
      out.ranges.layer[t][l] = passes == 2 ? percentile_range(rec.hist[t][l], rec.count[t][l], rec.mm[t][l], opt.percentile)
                                           : rec.mm[t][l];
    }
  }
  return true;
}

// ---- int8 model ----------------------------------------------------------------------------

namespace {

// GPTQ rounding of one layer (header: quantize_int8). w: float weights [cout][depth];
// scale: per-channel weight scale; q: int8 levels written here.
bool gptq_round(const std::vector<float>& w, const std::vector<float>& scale, int cout, int depth,
                const InputStats& st, bool centred, double damping, std::vector<int8_t>& q,
                std::string& error) {
  using Eigen::Index;
  const auto d = static_cast<Index>(depth);
  const double n = static_cast<double>(st.count);
  Eigen::MatrixXd h = Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
                          st.sum_outer.data(), d, d) / n;
  if (centred) {
    const Eigen::VectorXd mu = Eigen::Map<const Eigen::VectorXd>(st.sum.data(), d) / n;
    h -= mu * mu.transpose();
  }
  // Inputs that never vary carry no output error: any level will do (nearest, below).
  const double mean_diag = std::max(h.diagonal().mean(), std::numeric_limits<double>::min());
  for (Index k = 0; k < d; ++k) {
    if (!(h(k, k) > 1e-12 * mean_diag)) {
      h.row(k).setZero();
      h.col(k).setZero();
      h(k, k) = 1.0;
    }
  }
  h.diagonal().array() += damping * mean_diag;
  // Largest input energy first.
  std::vector<Index> order(static_cast<std::size_t>(d));
  for (Index k = 0; k < d; ++k) order[static_cast<std::size_t>(k)] = k;
  std::stable_sort(order.begin(), order.end(), [&](Index a, Index b) { return h(a, a) > h(b, b); });
  Eigen::MatrixXd hp(d, d);
  for (Index i = 0; i < d; ++i)
    for (Index j = 0; j < d; ++j) hp(i, j) = h(order[static_cast<std::size_t>(i)], order[static_cast<std::size_t>(j)]);
  // GPTQ needs the upper factor u of hp^-1 = u^T u. With J the order-reversing permutation and
  // J hp J = l l^T (Cholesky), hp^-1 = (J l^-T J)(J l^-1 J), so u = J l^-1 J: one
  // factorisation and one triangular inverse.
  Eigen::MatrixXd rev(d, d);
  for (Index i = 0; i < d; ++i)
    for (Index j = 0; j < d; ++j) rev(i, j) = hp(d - 1 - i, d - 1 - j);
  Eigen::LLT<Eigen::MatrixXd> llt(rev);
  if (llt.info() != Eigen::Success) {
    error = "input covariance is not positive definite";
    return false;
  }
  const Eigen::MatrixXd linv = llt.matrixL().solve(Eigen::MatrixXd::Identity(d, d));
  using RowMatrixD = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  RowMatrixD u(d, d);
  for (Index i = 0; i < d; ++i)
    for (Index j = 0; j < d; ++j) u(i, j) = linv(d - 1 - i, d - 1 - j);
  const auto co = static_cast<Index>(cout);
  RowMatrixD wp(co, d);
  for (Index c = 0; c < co; ++c)
    for (Index k = 0; k < d; ++k) wp(c, k) = static_cast<double>(w[static_cast<std::size_t>(c * d + order[static_cast<std::size_t>(k)])]);
  Eigen::MatrixXi qp(co, d);
  for (Index k = 0; k < d; ++k) {
    for (Index c = 0; c < co; ++c) {
      const double sc = static_cast<double>(scale[static_cast<std::size_t>(c)]);
      const double lv = std::clamp(std::round(wp(c, k) / sc), -static_cast<double>(kWeightMax), static_cast<double>(kWeightMax));
      qp(c, k) = static_cast<int>(lv);
      const double err = (wp(c, k) - lv * sc) / u(k, k);
      if (k + 1 < d) wp.row(c).tail(d - k - 1) -= err * u.row(k).tail(d - k - 1);
    }
  }
  for (Index c = 0; c < co; ++c)
    for (Index k = 0; k < d; ++k)
      q[static_cast<std::size_t>(c * d + order[static_cast<std::size_t>(k)])] = static_cast<int8_t>(qp(c, k));
  return true;
}

}  // namespace

bool quantize_int8(const tools::FloatModel& fm, const CalibrationResult& cal,
                   bool bias_correction, tools::Int8Model& out, std::string& error) {
  QuantizeOptions opt;
  opt.bias_correction = bias_correction;
  return quantize_int8(fm, cal, opt, out, error);
}

EqualizationScales equalization_scales(const CalibrationResult& cal, double equalize_max) {
  EqualizationScales a;
  for (std::size_t t = 0; t < kTowerCount; ++t) {
    for (std::size_t l = 0; l + 1 < kLayersPerTower; ++l) {
      const std::vector<float>& cm = cal.channel_max[t][l];
      const double top = cal.ranges.layer[t][l].max;
      a[t][l].assign(cm.size(), 1.0);
      for (std::size_t c = 0; c < cm.size(); ++c) {
        if (cm[c] > 0.0f && top > 0.0) a[t][l][c] = std::clamp(top / static_cast<double>(cm[c]), 1.0, equalize_max);
      }
    }
  }
  return a;
}

void apply_equalization(const EqualizationScales& a, tools::FloatModel& fm, CalibrationResult& cal) {
  const Preset& p = *fm.preset;
  for (int t = 0; t < kTowerCount; ++t) {
    const auto ts = static_cast<std::size_t>(t);
    for (int l = 0; l + 1 < kLayersPerTower; ++l) {
      const auto ls = static_cast<std::size_t>(l);
      const std::vector<double>& al = a[ts][ls];
      const auto nc = al.size();
      if (nc == 0) continue;
      // Layer l: output channel c (weight row, bias) times a_c.
      const LayerSpec s = layer_spec(p, t, l);
      const auto depth = static_cast<std::size_t>(s.depth);
      for (std::size_t c = 0; c < nc; ++c) {
        for (std::size_t k = 0; k < depth; ++k) fm.weight[ts][ls][c * depth + k] = static_cast<float>(fm.weight[ts][ls][c * depth + k] * al[c]);
        fm.bias[ts][ls][c] = static_cast<float>(fm.bias[ts][ls][c] * al[c]);
      }
      // Layer l+1: every weight reading channel c (conv patch element or HWC-flattened input
      // k has channel k % nc) divided by a_c.
      const LayerSpec sn = layer_spec(p, t, l + 1);
      const auto dn = static_cast<std::size_t>(sn.depth);
      std::vector<float>& wn = fm.weight[ts][ls + 1];
      for (std::size_t o = 0; o < static_cast<std::size_t>(sn.out_channels); ++o) {
        for (std::size_t k = 0; k < dn; ++k) wn[o * dn + k] = static_cast<float>(wn[o * dn + k] / al[k % nc]);
      }
      // Statistics: layer l's output, and layer l+1's input vectors.
      for (std::size_t i = 0; i < cal.out_mean[ts][ls].size(); ++i) cal.out_mean[ts][ls][i] *= al[i % nc];
      float top = 0.0f;
      for (std::size_t c = 0; c < nc; ++c) {
        cal.channel_max[ts][ls][c] = static_cast<float>(cal.channel_max[ts][ls][c] * al[c]);
        top = std::max(top, cal.channel_max[ts][ls][c]);
      }
      cal.ranges.layer[ts][ls].max = std::max(cal.ranges.layer[ts][ls].max, top);
      cal.observed_min_max.layer[ts][ls].max = std::max(cal.observed_min_max.layer[ts][ls].max, top);
      InputStats& st = cal.input_stats[ts][ls + 1];
      if (st.count > 0) {
        const auto d = static_cast<std::size_t>(st.depth);
        for (std::size_t i = 0; i < d; ++i) {
          st.sum[i] *= al[i % nc];
          for (std::size_t j = 0; j < d; ++j) st.sum_outer[i * d + j] *= al[i % nc] * al[j % nc];
        }
      }
    }
  }
}

bool quantize_int8(const tools::FloatModel& fm, const CalibrationResult& cal,
                   const QuantizeOptions& opt, tools::Int8Model& out, std::string& error) {
  QuantizeUsed used;
  return quantize_int8(fm, cal, opt, out, used, error);
}

bool quantize_int8(const tools::FloatModel& fm_in, const CalibrationResult& cal_in,
                   const QuantizeOptions& opt, tools::Int8Model& out, QuantizeUsed& used,
                   std::string& error) {
  const bool bias_correction = opt.bias_correction;
  if (!(opt.headroom >= 1.0)) {
    error = "headroom must be >= 1";
    return false;
  }
  tools::FloatModel fm_eq;
  CalibrationResult cal_eq;
  const bool equalize = opt.equalize_max > 0.0 || opt.headroom != 1.0;
  if (equalize) {
    if (cal_in.percentile != 0.0 && opt.equalize_max > 0.0) {
      error = "range equalisation needs min/max calibration ranges, not a percentile";
      return false;
    }
    if (opt.equalize_max > 0.0 && !(opt.equalize_max >= 1.0)) {
      error = "equalisation limit must be >= 1";
      return false;
    }
    fm_eq = fm_in;
    cal_eq = cal_in;
    if (opt.equalize_max > 0.0) {
      EqualizationScales a = equalization_scales(cal_in, opt.equalize_max);
      if (!opt.equalize_last)
        for (auto& tower : a) std::fill(tower[kLayersPerTower - 2].begin(), tower[kLayersPerTower - 2].end(), 1.0);
      apply_equalization(a, fm_eq, cal_eq);
    }
    for (auto& tower : cal_eq.ranges.layer)
      for (tools::Range& r : tower) r.max = static_cast<float>(r.max * opt.headroom);
  }
  used.float_model = equalize ? fm_eq : fm_in;
  used.ranges = equalize ? cal_eq.ranges : cal_in.ranges;
  const tools::FloatModel& fm = equalize ? fm_eq : fm_in;
  const CalibrationResult& cal = equalize ? cal_eq : cal_in;
  out = tools::quantize_model(fm, cal.ranges);
  const Preset& p = *fm.preset;
  if (opt.rounding == WeightRounding::gptq) {
    for (int t = 0; t < kTowerCount; ++t) {
      for (int l = 0; l < kLayersPerTower; ++l) {
        const auto ts = static_cast<std::size_t>(t);
        const auto ls = static_cast<std::size_t>(l);
        const InputStats& st = cal.input_stats[ts][ls];
        const LayerSpec s = layer_spec(p, t, l);
        if (st.count == 0) continue;  // no statistics: nearest
        if (st.depth != s.depth) {
          error = "internal: input statistics of the wrong depth";
          return false;
        }
        if (!gptq_round(fm.weight[ts][ls], out.weight_scale[ts][ls], s.out_channels, s.depth, st,
                        bias_correction, opt.damping, out.weight[ts][ls], error)) {
          error = std::string(kTowerPrefix[ts]) + "." + std::string(kLayerNames[ls]) + ": " + error;
          return false;
        }
      }
    }
  }
  // Input: the mean pixel (minus the model mean) per channel, and the mean error the input's
  // int8 rounding adds (with scale 1 and a fractional mean this is a constant offset).
  std::array<double, kInputChannels> in_mean{}, in_err{};
  for (std::size_t c = 0; c < kInputChannels; ++c) {
    double n = 0, sx = 0, se = 0;
    for (int v = 0; v < 256; ++v) {
      const auto cnt = static_cast<double>(cal.pixel_histogram[c][static_cast<std::size_t>(v)]);
      if (cnt == 0) continue;
      const float real = static_cast<float>(v) - kInputMean;
      const int8_t q = quantize_value(real, out.input_scale, out.input_zp);
      const double deq = static_cast<double>(out.input_scale) * (static_cast<double>(q) - out.input_zp);
      n += cnt;
      sx += cnt * static_cast<double>(real);
      se += cnt * (deq - static_cast<double>(real));
    }
    in_mean[c] = n > 0 ? sx / n : 0.0;
    in_err[c] = n > 0 ? se / n : 0.0;
  }
  for (int t = 0; t < kTowerCount; ++t) {
    const auto ts = static_cast<std::size_t>(t);
    for (int l = 0; l < kLayersPerTower; ++l) {
      const auto ls = static_cast<std::size_t>(l);
      const LayerSpec s = layer_spec(p, t, l);
      const auto depth = static_cast<std::size_t>(s.depth);
      const double s_in = l == 0 ? out.input_scale : out.out_scale[ts][ls - 1];
      // Expected value of each of the depth inputs of an output channel.
      std::vector<double> e_in(depth, 0.0), e_err(depth, 0.0);
      if (l == 0) {
        for (std::size_t k = 0; k < depth; ++k) {
          e_in[k] = in_mean[k % kInputChannels];
          e_err[k] = in_err[k % kInputChannels];
        }
      } else {
        const std::vector<double>& prev = cal.out_mean[ts][ls - 1];
        if (s.kind == LayerKind::conv_relu_pool) {
          const auto cin = static_cast<std::size_t>(s.in.c);
          std::vector<double> ch(cin, 0.0);
          for (std::size_t i = 0; i < prev.size(); ++i) ch[i % cin] += prev[i];
          for (double& v : ch) v /= static_cast<double>(prev.size() / cin);
          for (std::size_t k = 0; k < depth; ++k) e_in[k] = ch[k % cin];
        } else {
          if (prev.size() != depth) {
            error = "internal: calibration mean of layer input has the wrong size";
            return false;
          }
          e_in = prev;
        }
      }
      const std::vector<float>& w = fm.weight[ts][ls];
      const std::vector<float>& b = fm.bias[ts][ls];
      for (std::size_t c = 0; c < static_cast<std::size_t>(s.out_channels); ++c) {
        const double sw = out.weight_scale[ts][ls][c];
        double shift = 0.0;
        if (bias_correction) {
          for (std::size_t k = 0; k < depth; ++k) {
            const double wq = sw * out.weight[ts][ls][c * depth + k];
            shift += (wq - static_cast<double>(w[c * depth + k])) * e_in[k] + wq * e_err[k];
          }
        }
        const double bq = std::round((static_cast<double>(b[c]) - shift) / (s_in * sw));
        if (!(std::fabs(bq) <= static_cast<double>(std::numeric_limits<int32_t>::max()))) {
          char msg[160];
          std::snprintf(msg, sizeof msg, "%s.%s channel %zu: bias %g at scale %g does not fit int32",
                        std::string(kTowerPrefix[ts]).c_str(), std::string(kLayerNames[ls]).c_str(), c,
                        static_cast<double>(b[c]), s_in * sw);
          error = msg;
          return false;
        }
        out.bias[ts][ls][c] = static_cast<int32_t>(bq);
      }
    }
  }
  return true;
}

// ---- Compare -------------------------------------------------------------------------------

bool compare(const LoadedModel& float_model, const LoadedModel& int8_model,
             const FrameSource& frames, const std::vector<std::size_t>& rows,
             CompareResult& out, std::string& error) {
  const Preset& p = *float_model.view.preset;
  if (int8_model.view.preset != &p) {
    error = std::string("float model is preset ") + std::string(p.name) + ", int8 model is " +
            std::string(int8_model.view.preset->name);
    return false;
  }
  if (rows.empty()) {
    error = "no frames to compare on";
    return false;
  }
  tools::AlignedBytes fa(FloatEngine::arena_bytes(p));
  tools::AlignedBytes qa(Int8Engine::arena_bytes(p));
  FloatEngine fe;
  Int8Engine qe;
  if (auto s = fe.prepare(float_model.view, fa.span()); !s) {
    error = std::string("float engine: ") + s.error().what();
    return false;
  }
  if (auto s = qe.prepare(int8_model.view, qa.span()); !s) {
    error = std::string("int8 engine: ") + s.error().what();
    return false;
  }
  out = CompareResult{};
  out.labels = frames.has_labels();
  std::array<double, kOutputCount> sum_err{}, sum_lf{}, sum_lq{};
  std::array<std::vector<double>, kOutputCount> errs;
  tools::Image img;
  for (std::size_t i = 0; i < rows.size(); ++i) {
    if (!frames.load(rows[i], img, error)) return false;
    Outputs f{}, q{};
    if (auto s = fe.run(img.view(), f); !s) {
      error = frames.name(rows[i]) + ": float engine: " + s.error().what();
      return false;
    }
    if (auto s = qe.run(img.view(), q); !s) {
      error = frames.name(rows[i]) + ": int8 engine: " + s.error().what();
      return false;
    }
    out.rows.push_back(rows[i]);
    out.float_out.push_back(f);
    out.int8_out.push_back(q);
    for (std::size_t j = 0; j < kOutputCount; ++j) {
      OutputStats& st = out.out[j];
      if (i == 0) {
        st.float_min = st.float_max = f[j];
      }
      st.float_min = std::min(st.float_min, f[j]);
      st.float_max = std::max(st.float_max, f[j]);
      const double e = std::fabs(static_cast<double>(q[j]) - static_cast<double>(f[j]));
      st.max_abs_err = std::max(st.max_abs_err, e);
      sum_err[j] += e;
      errs[j].push_back(e);
      if (out.labels) {
        const double lab = frames.label(rows[i])[j];
        sum_lf[j] += std::fabs(static_cast<double>(f[j]) - lab);
        sum_lq[j] += std::fabs(static_cast<double>(q[j]) - lab);
      }
    }
  }
  out.frames = rows.size();
  const double n = static_cast<double>(rows.size());
  for (std::size_t j = 0; j < kOutputCount; ++j) {
    out.out[j].mean_abs_err = sum_err[j] / n;
    std::sort(errs[j].begin(), errs[j].end());
    out.out[j].p99_abs_err = errs[j][std::min(errs[j].size() - 1, static_cast<std::size_t>(std::ceil(0.99 * n)) - 1)];
    out.out[j].label_mae_float = sum_lf[j] / n;
    out.out[j].label_mae_int8 = sum_lq[j] / n;
  }
  return true;
}

std::string compare_json(const CompareResult& r) {
  json j;
  j["frames"] = r.frames;
  j["labels"] = r.labels;
  json outs = json::object();
  for (std::size_t k = 0; k < kOutputCount; ++k) {
    const OutputStats& s = r.out[k];
    json o = {{"float_min", s.float_min},
              {"float_max", s.float_max},
              {"max_abs_err", s.max_abs_err},
              {"mean_abs_err", s.mean_abs_err},
              {"p99_abs_err", s.p99_abs_err},
              {"max_err_percent_of_range", s.max_err_percent_of_range()},
              {"p99_err_percent_of_range", s.percent_of_range(s.p99_abs_err)},
              {"mean_err_percent_of_range", s.percent_of_range(s.mean_abs_err)}};
    if (r.labels) {
      o["label_mae_float"] = s.label_mae_float;
      o["label_mae_int8"] = s.label_mae_int8;
    }
    outs[std::string(kOutputNames[k])] = o;
  }
  j["outputs"] = outs;
  return j.dump(2) + "\n";
}

std::string compare_table(const CompareResult& r) {
  std::ostringstream o;
  char line[256];
  std::snprintf(line, sizeof line, "%zu frames; errors |int8 - float| as %% of the float output's range\n"
                "%-3s %11s %11s %9s %9s %9s", r.frames, "out", "float min", "float max", "max %", "p99 %", "mean %");
  o << line;
  if (r.labels) o << "   MAE float    MAE int8";
  o << "\n";
  for (std::size_t k = 0; k < kOutputCount; ++k) {
    const OutputStats& s = r.out[k];
    std::snprintf(line, sizeof line, "%-3s %11.6f %11.6f %9.3f %9.3f %9.3f",
                  std::string(kOutputNames[k]).c_str(), static_cast<double>(s.float_min),
                  static_cast<double>(s.float_max), s.max_err_percent_of_range(),
                  s.percent_of_range(s.p99_abs_err), s.percent_of_range(s.mean_abs_err));
    o << line;
    if (r.labels) {
      std::snprintf(line, sizeof line, " %11.5f %11.5f", s.label_mae_float, s.label_mae_int8);
      o << line;
    }
    o << "\n";
  }
  return o.str();
}

std::string compare_per_frame_csv(const CompareResult& r, const FrameSource& frames) {
  std::ostringstream o;
  o << "row,name";
  for (const char* pre : {"float_", "int8_", "err_pct_"}) {
    for (std::size_t k = 0; k < kOutputCount; ++k) o << "," << pre << kOutputNames[k];
  }
  o << "\n";
  char num[40];
  for (std::size_t i = 0; i < r.rows.size(); ++i) {
    o << r.rows[i] << "," << frames.name(r.rows[i]);
    for (const Outputs* v : {&r.float_out[i], &r.int8_out[i]}) {
      for (std::size_t k = 0; k < kOutputCount; ++k) {
        std::snprintf(num, sizeof num, ",%.9g", static_cast<double>((*v)[k]));
        o << num;
      }
    }
    for (std::size_t k = 0; k < kOutputCount; ++k) {
      const double e = std::fabs(static_cast<double>(r.int8_out[i][k]) - static_cast<double>(r.float_out[i][k]));
      std::snprintf(num, sizeof num, ",%.5f", r.out[k].percent_of_range(e));
      o << num;
    }
    o << "\n";
  }
  return o.str();
}

}  // namespace canopy::nn::quantize
