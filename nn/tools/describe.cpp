// Topology description printed by mtrl-describe (JSON for the trainer, Markdown for docs).
#include <cstdio>
#include <sstream>
#include <string>

#include "nn/tools/tools.hpp"

namespace canopy::nn::tools {
namespace {

const char* kind_name(LayerKind k) {
  switch (k) {
    case LayerKind::conv_relu_pool: return "conv_relu_pool";
    case LayerKind::dense_relu: return "dense_relu";
    case LayerKind::head: return "head";
  }
  return "?";
}

std::string shape_json(const Shape3& s) {
  std::ostringstream o;
  o << "{\"h\": " << s.h << ", \"w\": " << s.w << ", \"c\": " << s.c << "}";
  return o.str();
}

std::string quoted(std::string_view s) { return "\"" + std::string(s) + "\""; }

std::string with_commas(int64_t v) {
  std::string s = std::to_string(v);
  for (int i = static_cast<int>(s.size()) - 3; i > 0; i -= 3) s.insert(static_cast<std::size_t>(i), ",");
  return s;
}

}  // namespace

std::string describe_json(const Preset& p) {
  std::ostringstream o;
  char mean[32];
  std::snprintf(mean, sizeof mean, "%.8g", static_cast<double>(kInputMean));
  o << "{\n  \"name\": " << quoted(p.name) << ",\n  \"id\": " << int{p.id} << ",\n";
  o << "  \"input\": {\"shape\": [" << p.input_h << ", " << p.input_w << ", " << kInputChannels
    << "], \"layout\": \"HWC\", \"channel_order\": \"BGR\", \"range\": [0, 255], \"mean\": "
    << mean << "},\n";
  o << "  \"input_mean\": " << mean << ",\n";
  o << "  \"conv_channels\": [" << p.conv_channels[0] << ", " << p.conv_channels[1] << ", "
    << p.conv_channels[2] << "],\n";
  o << "  \"dense_widths\": [" << p.dense_widths[0] << ", " << p.dense_widths[1] << ", "
    << p.dense_widths[2] << "],\n";
  o << "  \"outputs\": [";
  for (int i = 0; i < kOutputCount; ++i) o << (i ? ", " : "") << quoted(kOutputNames[static_cast<std::size_t>(i)]);
  o << "],\n  \"towers\": [\n";
  for (int t = 0; t < kTowerCount; ++t) {
    const auto ts = static_cast<std::size_t>(t);
    o << "    {\"prefix\": " << quoted(kTowerPrefix[ts]) << ", \"name\": "
      << (t == 0 ? "\"position\"" : "\"rotation\"") << ", \"outputs\": [";
    for (int h = 0; h < kTowerHeads[ts]; ++h)
      o << (h ? ", " : "") << quoted(kOutputNames[static_cast<std::size_t>(kTowerFirstOutput[ts] + h)]);
    o << "],\n     \"layers\": [\n";
    for (int l = 0; l < kLayersPerTower; ++l) {
      const LayerSpec s = layer_spec(p, t, l);
      const std::string name = std::string(kTowerPrefix[ts]) + "." +
                               std::string(kLayerNames[static_cast<std::size_t>(l)]);
      o << "       {\"name\": " << quoted(kLayerNames[static_cast<std::size_t>(l)])
        << ", \"kind\": " << quoted(kind_name(s.kind)) << ", \"in\": " << shape_json(s.in)
        << ", \"conv_out\": " << shape_json(s.conv_out) << ", \"out\": " << shape_json(s.out)
        << ", \"out_channels\": " << s.out_channels << ", \"depth\": " << s.depth
        << ", \"weight_shape\": [";
      for (int k = 0; k < s.weight_rank; ++k) o << (k ? ", " : "") << s.weight_shape[static_cast<std::size_t>(k)];
      o << "], \"weight_layout\": " << (s.weight_rank == 4 ? "\"OHWI\"" : "\"OI\"")
        << ", \"relu\": " << (s.kind == LayerKind::head ? "false" : "true")
        << ", \"pool\": " << (s.kind == LayerKind::conv_relu_pool ? "true" : "false")
        << ", \"parameters\": " << s.parameters() << ", \"macs\": " << s.macs()
        << ", \"tensors\": {\"weight\": " << quoted(name + ".weight") << ", \"bias\": "
        << quoted(name + ".bias");
      if (s.kind != LayerKind::head) o << ", \"out\": " << quoted(name + ".out");
      o << "}}" << (l + 1 < kLayersPerTower ? "," : "") << "\n";
    }
    o << "     ]}" << (t + 1 < kTowerCount ? "," : "") << "\n";
  }
  o << "  ],\n";
  o << "  \"parameters\": " << preset_parameters(p) << ",\n";
  o << "  \"macs\": " << preset_macs(p) << ",\n";
  o << "  \"float_weight_bytes\": " << preset_float_weight_bytes(p) << ",\n";
  o << "  \"int8_weight_bytes\": " << preset_int8_weight_bytes(p) << ",\n";
  o << "  \"arena_bytes\": {\"float_reference\": " << float_arena_bytes(p)
    << ", \"int8_reference\": " << int8_reference_arena_bytes(p)
    << ", \"int8\": " << int8_arena_bytes(p) << "}\n}";
  return o.str();
}

std::string describe_all_json() {
  std::ostringstream o;
  o << "{\"format\": \"canopy-mtrl-presets\", \"version\": 1,\n\"presets\": [\n";
  for (std::size_t i = 0; i < kPresets.size(); ++i) {
    o << describe_json(*kPresets[i]) << (i + 1 < kPresets.size() ? ",\n" : "\n");
  }
  o << "]}\n";
  return o.str();
}

std::string describe_markdown() {
  std::ostringstream o;
  o << "| preset | input | dense | parameters | MACs / inference | float32 weights | int8 weights "
       "| int8 arena (optimised) | int8 arena (reference) | float arena |\n";
  o << "|---|---|---|---:|---:|---:|---:|---:|---:|---:|\n";
  for (const Preset* p : kPresets) {
    o << "| `" << p->name << "` | " << p->input_h << "x" << p->input_w << "x3 | "
      << p->dense_widths[0] << "/" << p->dense_widths[1] << "/" << p->dense_widths[2] << " | "
      << with_commas(preset_parameters(*p)) << " | " << with_commas(preset_macs(*p)) << " | "
      << with_commas(preset_float_weight_bytes(*p)) << " B | "
      << with_commas(preset_int8_weight_bytes(*p)) << " B | "
      << with_commas(static_cast<int64_t>(int8_arena_bytes(*p))) << " B | "
      << with_commas(static_cast<int64_t>(int8_reference_arena_bytes(*p))) << " B | "
      << with_commas(static_cast<int64_t>(float_arena_bytes(*p))) << " B |\n";
  }
  return o.str();
}

}  // namespace canopy::nn::tools
