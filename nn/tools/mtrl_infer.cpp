// mtrl-infer: runs a model file on one PPM frame and prints the seven outputs.
//   mtrl-infer --model M --image I.ppm [--json] [--engine optimised|reference] [--dump DIR]
// float32 models run on the float reference; int8 models on the optimised engine (default) or
// the int8 reference. --dump DIR writes every layer's tensor, the weights and the
// quantisation parameters as .npy plus DIR/manifest.json (runs the reference engines).
#include <sys/stat.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <sstream>
#include <string>
#include <vector>

#include "canopy_version.hpp"
#include "nn/tools/tools.hpp"

using namespace canopy::nn;

namespace {

constexpr const char* kUsage =
    "usage: mtrl-infer --model FILE --image FRAME.ppm [--json] [--engine optimised|reference] [--dump DIR]\n";

int usage(const std::string& msg) {
  std::fprintf(stderr, "mtrl-infer: %s\n%s", msg.c_str(), kUsage);
  return 2;
}

std::string jnum(double v) {
  char b[64];
  std::snprintf(b, sizeof b, "%.9g", v);
  return b;
}

struct Dumper {
  std::string dir;
  std::string error;
  std::ostringstream tensors;  // manifest entries
  bool first = true;

  void add_entry(const std::string& json) {
    tensors << (first ? "\n    " : ",\n    ") << json;
    first = false;
  }

  bool write_npy(const std::string& file, const void* data, std::size_t elem, const char* dtype,
                 std::vector<std::size_t> shape) {
    const auto bytes = tools::encode_npy(data, elem, dtype, shape);
    std::string err;
    if (!tools::write_file(dir + "/" + file, bytes, err)) {
      if (error.empty()) error = err;
      return false;
    }
    return true;
  }

  static std::string shape_json(const std::vector<std::size_t>& s) {
    std::string r = "[";
    for (std::size_t i = 0; i < s.size(); ++i) r += (i ? ", " : "") + std::to_string(s[i]);
    return r + "]";
  }

  static void observe(void* ctx, const LayerObservation& o) {
    auto* d = static_cast<Dumper*>(ctx);
    std::string name = o.tower < 0 ? std::string("input")
                                   : std::string(kTowerPrefix[static_cast<std::size_t>(o.tower)]) + "." +
                                         std::string(kLayerNames[static_cast<std::size_t>(o.layer)]) + "." + o.stage;
    std::vector<std::size_t> shape;
    if (o.shape.h == 1 && o.shape.w == 1) {
      shape = {static_cast<std::size_t>(o.shape.c)};
    } else {
      shape = {static_cast<std::size_t>(o.shape.h), static_cast<std::size_t>(o.shape.w),
               static_cast<std::size_t>(o.shape.c)};
    }
    const char* dtype = o.dtype == 1 ? "|i1" : o.dtype == 2 ? "<i4" : "<f4";
    const std::size_t elem = o.dtype == 1 ? 1 : 4;
    d->write_npy(name + ".npy", o.data, elem, dtype, shape);
    std::string e = "{\"name\": \"" + name + "\", \"file\": \"" + name + ".npy\", \"role\": \"activation\", \"dtype\": \"" +
                    (o.dtype == 1 ? "int8" : o.dtype == 2 ? "int32" : "float32") + "\", \"shape\": " + shape_json(shape);
    if (o.dtype == 1) e += ", \"scale\": " + jnum(o.scale) + ", \"zero_point\": " + std::to_string(o.zero_point);
    d->add_entry(e + "}");
  }

  void weights(const format::ModelView& m) {
    const bool int8 = m.kind == format::ModelKind::int8;
    for (int t = 0; t < kTowerCount; ++t) {
      float s_in = int8 ? m.input.scales[0] : 0.0f;
      for (int l = 0; l < kLayersPerTower; ++l) {
        const LayerSpec s = layer_spec(*m.preset, t, l);
        const format::LayerTensors& lt = m.layers[static_cast<std::size_t>(t)][static_cast<std::size_t>(l)];
        const std::string base = std::string(kTowerPrefix[static_cast<std::size_t>(t)]) + "." +
                                 std::string(kLayerNames[static_cast<std::size_t>(l)]);
        std::vector<std::size_t> wshape;
        for (int k = 0; k < s.weight_rank; ++k) wshape.push_back(static_cast<std::size_t>(s.weight_shape[static_cast<std::size_t>(k)]));
        const std::vector<std::size_t> bshape = {static_cast<std::size_t>(s.out_channels)};
        write_npy(base + ".weight.npy", lt.weight.data, int8 ? 1 : 4, int8 ? "|i1" : "<f4", wshape);
        write_npy(base + ".bias.npy", lt.bias.data, 4, int8 ? "<i4" : "<f4", bshape);
        std::string e = "{\"name\": \"" + base + ".weight\", \"file\": \"" + base + ".weight.npy\", \"role\": \"weight\", \"dtype\": \"" +
                        (int8 ? "int8" : "float32") + "\", \"shape\": " + shape_json(wshape);
        if (int8) {
          write_npy(base + ".weight_scale.npy", lt.weight.scales, 4, "<f4", bshape);
          e += ", \"scales_file\": \"" + base + ".weight_scale.npy\", \"zero_point\": 0";
        }
        add_entry(e + "}");
        e = "{\"name\": \"" + base + ".bias\", \"file\": \"" + base + ".bias.npy\", \"role\": \"bias\", \"dtype\": \"" +
            (int8 ? "int32" : "float32") + "\", \"shape\": " + shape_json(bshape) + "}";
        add_entry(e);
        if (!int8) continue;
        // Requantisation parameters exactly as prepare() derives them.
        std::vector<int32_t> mult(static_cast<std::size_t>(s.out_channels));
        std::vector<int32_t> shift(mult.size());
        std::vector<float> head_scale(mult.size());
        const bool head = s.kind == LayerKind::head;
        for (std::size_t c = 0; c < mult.size(); ++c) {
          if (head) {
            head_scale[c] = static_cast<float>(static_cast<double>(s_in) * static_cast<double>(lt.weight.scales[c]));
          } else {
            const QuantizedMultiplier q = quantize_multiplier(static_cast<double>(s_in) * static_cast<double>(lt.weight.scales[c]) /
                                                              static_cast<double>(lt.output.scales[0]));
            mult[c] = q.multiplier;
            shift[c] = q.shift;
          }
        }
        if (head) {
          write_npy(base + ".output_scale.npy", head_scale.data(), 4, "<f4", bshape);
          add_entry("{\"name\": \"" + base + ".output_scale\", \"file\": \"" + base +
                    ".output_scale.npy\", \"role\": \"head_dequant\", \"dtype\": \"float32\", \"shape\": " + shape_json(bshape) + "}");
        } else {
          write_npy(base + ".multiplier.npy", mult.data(), 4, "<i4", bshape);
          write_npy(base + ".shift.npy", shift.data(), 4, "<i4", bshape);
          add_entry("{\"name\": \"" + base + ".requant\", \"role\": \"requant\", \"multiplier_file\": \"" + base +
                    ".multiplier.npy\", \"shift_file\": \"" + base + ".shift.npy\", \"input_scale\": " + jnum(s_in) +
                    ", \"output_scale\": " + jnum(lt.output.scales[0]) + ", \"output_zero_point\": " +
                    std::to_string(lt.output.zero_points[0]) + ", \"act_min\": " +
                    std::to_string(lt.output.zero_points[0] > -128 ? lt.output.zero_points[0] : -128) + ", \"act_max\": 127}");
          s_in = lt.output.scales[0];
        }
      }
    }
  }
};

}  // namespace

int main(int argc, char** argv) {
  if (const int rc = canopy::tool_info_flags(argc, argv, "mtrl-infer", kUsage); rc >= 0) return rc;
  std::string model_path;
  std::string image_path;
  std::string dump_dir;
  std::string engine = "optimised";
  bool json = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&](std::string& dst) {
      if (i + 1 >= argc) return false;
      dst = argv[++i];
      return true;
    };
    if (a == "--model") {
      if (!value(model_path)) return usage("--model needs a file");
    } else if (a == "--image") {
      if (!value(image_path)) return usage("--image needs a file");
    } else if (a == "--dump") {
      if (!value(dump_dir)) return usage("--dump needs a directory");
    } else if (a == "--engine") {
      if (!value(engine) || (engine != "optimised" && engine != "reference"))
        return usage("--engine must be optimised or reference");
    } else if (a == "--json") {
      json = true;
    } else {
      return usage("unknown argument '" + a + "'");
    }
  }
  if (model_path.empty() || image_path.empty()) return usage("--model and --image are required");

  tools::AlignedBytes file;
  std::string err;
  if (!tools::read_file(model_path, file, err)) {
    std::fprintf(stderr, "mtrl-infer: %s\n", err.c_str());
    return 1;
  }
  auto preset = format::peek_preset(file.span());
  if (!preset) {
    std::fprintf(stderr, "mtrl-infer: '%s': %s\n", model_path.c_str(), preset.error().what());
    return 1;
  }
  const Preset& p = **preset;
  auto view = format::decode(file.span(), p);
  if (!view) {
    std::fprintf(stderr, "mtrl-infer: '%s': %s\n", model_path.c_str(), view.error().what());
    return 1;
  }
  tools::Image img;
  if (!tools::read_ppm(image_path, img, err, p.input_h, p.input_w)) {
    std::fprintf(stderr, "mtrl-infer: %s\n", err.c_str());
    return 1;
  }
  const format::ModelView& m = *view;
  const bool int8 = m.kind == format::ModelKind::int8;
  Dumper dumper;
  if (!dump_dir.empty()) {
    if (::mkdir(dump_dir.c_str(), 0755) != 0 && errno != EEXIST) {
      std::fprintf(stderr, "mtrl-infer: cannot create '%s': %s\n", dump_dir.c_str(), std::strerror(errno));
      return 1;
    }
    dumper.dir = dump_dir;
    if (int8) engine = "reference";  // the observer hooks live in the reference engines
  }
  Outputs out{};
  canopy::Status<EngineError> st;
  std::string used;
  if (!int8) {
    used = "float32 reference";
    tools::AlignedBytes arena(FloatEngine::arena_bytes(p));
    FloatEngine e;
    st = e.prepare(m, arena.span());
    if (st && !dump_dir.empty()) e.set_observer(&Dumper::observe, &dumper);
    if (st) st = e.run(img.view(), out);
  } else if (engine == "reference") {
    used = "int8 reference";
    tools::AlignedBytes arena(Int8ReferenceEngine::arena_bytes(p));
    Int8ReferenceEngine e;
    st = e.prepare(m, arena.span());
    if (st && !dump_dir.empty()) e.set_observer(&Dumper::observe, &dumper);
    if (st) st = e.run(img.view(), out);
  } else {
    used = std::string("int8 optimised (") + Int8Engine::kernels() + ")";
    tools::AlignedBytes arena(Int8Engine::arena_bytes(p));
    Int8Engine e;
    st = e.prepare(m, arena.span());
    if (st) st = e.run(img.view(), out);
  }
  if (!st) {
    std::fprintf(stderr, "mtrl-infer: %s: %s\n", engine_error_name(st.error().code), st.error().what());
    return 1;
  }
  if (!dump_dir.empty()) {
    dumper.weights(m);
    std::ostringstream man;
    man << "{\n  \"format\": \"canopy-mtrl-dump\", \"version\": 1,\n  \"model\": \"" << model_path
        << "\",\n  \"preset\": \"" << p.name << "\",\n  \"kind\": \"" << (int8 ? "int8" : "float32")
        << "\",\n  \"engine\": \"" << used << "\",\n  \"input_mean\": " << jnum(m.input_mean)
        << ",\n  \"outputs\": {";
    for (int k = 0; k < kOutputCount; ++k)
      man << (k ? ", " : "") << "\"" << kOutputNames[static_cast<std::size_t>(k)] << "\": " << jnum(out[static_cast<std::size_t>(k)]);
    man << "},\n  \"tensors\": [" << dumper.tensors.str() << "\n  ]\n}\n";
    const std::string text = man.str();
    if (!dumper.error.empty() ||
        !tools::write_file(dump_dir + "/manifest.json", std::as_bytes(std::span(text.data(), text.size())), err)) {
      std::fprintf(stderr, "mtrl-infer: dump failed: %s\n", dumper.error.empty() ? err.c_str() : dumper.error.c_str());
      return 1;
    }
  }
  if (json) {
    std::printf("{\"model\": \"%s\", \"preset\": \"%s\", \"kind\": \"%s\", \"engine\": \"%s\", \"outputs\": {",
                model_path.c_str(), std::string(p.name).c_str(), int8 ? "int8" : "float32", used.c_str());
    for (int k = 0; k < kOutputCount; ++k)
      std::printf("%s\"%s\": %s", k ? ", " : "", std::string(kOutputNames[static_cast<std::size_t>(k)]).c_str(),
                  jnum(out[static_cast<std::size_t>(k)]).c_str());
    std::printf("}}\n");
  } else {
    std::printf("model %s (%s, %s), engine %s\n", model_path.c_str(), std::string(p.name).c_str(),
                int8 ? "int8" : "float32", used.c_str());
    for (int k = 0; k < kOutputCount; ++k)
      std::printf("%-3s %s\n", std::string(kOutputNames[static_cast<std::size_t>(k)]).c_str(),
                  jnum(out[static_cast<std::size_t>(k)]).c_str());
  }
  return 0;
}
