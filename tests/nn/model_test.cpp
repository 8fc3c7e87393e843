// Topology: the paper's parameter count, derived shapes, and the committed JSON.
#include <gtest/gtest.h>

#include <fstream>
#include <sstream>

#include "nn/model/model.hpp"
#include "nn/tools/tools.hpp"

using namespace canopy::nn;

TEST(NnModel, PaperPresetHasThePublishedParameterCount) {
  EXPECT_EQ(preset_parameters(kPresetPaper), 43'416'555);
  // 173.7 MB as float32 (DESIGN §6).
  EXPECT_NEAR(static_cast<double>(preset_float_weight_bytes(kPresetPaper)) / 1e6, 173.7, 0.05);
}

TEST(NnModel, PaperTowerShapesFollowValidConvAndFloorPooling) {
  const int expect_hw[3][2] = {{222, 111}, {109, 54}, {52, 26}};
  for (int l = 0; l < kConvCount; ++l) {
    const LayerSpec s = layer_spec(kPresetPaper, 0, l);
    EXPECT_EQ(s.conv_out.h, expect_hw[l][0]);
    EXPECT_EQ(s.out.h, expect_hw[l][1]);
    EXPECT_EQ(s.weight_shape[3], l == 0 ? 3 : s.in.c);
  }
  EXPECT_EQ(layer_spec(kPresetPaper, 0, 3).depth, 26 * 26 * 64);
  EXPECT_EQ(layer_spec(kPresetPaper, 0, 6).out_channels, 3);
  EXPECT_EQ(layer_spec(kPresetPaper, 1, 6).out_channels, 4);
}

TEST(NnModel, F405PresetFitsFlashAndArena) {
  // int8 weights + biases must leave room for firmware in 1 MB of flash.
  EXPECT_LT(preset_int8_weight_bytes(kPresetF405), 600 * 1024);
  EXPECT_LE(int8_arena_bytes(kPresetF405), 64u * 1024u);
}

TEST(NnModel, PresetsAreFoundByNameAndId) {
  EXPECT_EQ(find_preset("paper"), &kPresetPaper);
  EXPECT_EQ(find_preset(uint8_t{2}), &kPresetF405);
  EXPECT_EQ(find_preset("nope"), nullptr);
}

TEST(NnModel, PresetsJsonMatchesHeader) {
  std::ifstream f(std::string(CANOPY_SOURCE_DIR) + "/nn/model/presets.json");
  ASSERT_TRUE(f.good()) << "nn/model/presets.json missing";
  std::stringstream ss;
  ss << f.rdbuf();
  EXPECT_EQ(ss.str(), tools::describe_all_json())
      << "nn/model/presets.json is stale: regenerate with mtrl-describe > nn/model/presets.json";
}
