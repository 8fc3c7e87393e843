// Model file: round trip and every rejection the loader promises, with its message.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <string>

#include "nn/format/format.hpp"
#include "nn/tools/tools.hpp"

using namespace canopy::nn;
using format::ErrorCode;

namespace {

std::vector<std::byte> f405_int8() { return tools::encode_int8_model(tools::random_int8_model(kPresetF405, 7)); }
std::vector<std::byte> f405_float() { return tools::encode_float_model(tools::random_float_model(kPresetF405, 7)); }

// Rewrites the trailing CRC so a deliberate edit is seen by the check after the CRC.
void fix_crc(std::vector<std::byte>& f) {
  const uint32_t c = format::crc32(std::span<const std::byte>(f.data(), f.size() - 4));
  std::memcpy(f.data() + f.size() - 4, &c, 4);
}

format::Error decode_error(const std::vector<std::byte>& f, const Preset& p = kPresetF405) {
  tools::AlignedBytes a = tools::to_aligned(f);
  auto r = format::decode(a.span(), p);
  EXPECT_FALSE(r.has_value());
  if (r.has_value()) return format::Error{ErrorCode::buffer_too_small, {}};
  return r.error();
}

bool contains(const format::Error& e, const char* s) { return std::strstr(e.what(), s) != nullptr; }

// Offset of tensor `name`'s entry in the table.
std::size_t entry_of(const std::vector<std::byte>& f, const char* name) {
  uint16_t n = 0;
  std::memcpy(&n, f.data() + 34, 2);
  for (std::size_t i = 0; i < n; ++i) {
    const std::size_t at = format::kHeaderBytes + i * format::kTensorEntryBytes;
    if (std::strncmp(reinterpret_cast<const char*>(f.data() + at), name, format::kNameBytes) == 0) return at;
  }
  ADD_FAILURE() << "no tensor " << name;
  return 0;
}

}  // namespace

TEST(NnFormat, Crc32MatchesTheZlibCheckValue) {
  const char* s = "123456789";
  EXPECT_EQ(format::crc32(std::as_bytes(std::span(s, 9))), 0xCBF43926u);
}

TEST(NnFormat, Int8ModelRoundTripsWithAllTensorsMapped) {
  const tools::Int8Model m = tools::random_int8_model(kPresetF405, 3);
  tools::AlignedBytes a = tools::to_aligned(tools::encode_int8_model(m));
  auto r = format::decode(a.span(), kPresetF405, format::ModelKind::int8);
  ASSERT_TRUE(r.has_value()) << r.error().what();
  EXPECT_EQ(r->kind, format::ModelKind::int8);
  EXPECT_FLOAT_EQ(r->input.scales[0], m.input_scale);
  const auto& fc1 = r->layers[1][3];
  EXPECT_EQ(std::memcmp(fc1.weight.data, m.weight[1][3].data(), m.weight[1][3].size()), 0);
  EXPECT_EQ(fc1.weight.quant_count, 96u);
  EXPECT_FLOAT_EQ(fc1.weight.scales[5], m.weight_scale[1][3][5]);
  EXPECT_EQ(fc1.output.zero_points[0], m.out_zp[1][3]);
  EXPECT_EQ(reinterpret_cast<uintptr_t>(fc1.weight.data) % format::kDataAlignment, 0u);
}

TEST(NnFormat, FloatModelRoundTrips) {
  const tools::FloatModel m = tools::random_float_model(kPresetF405, 3);
  tools::AlignedBytes a = tools::to_aligned(tools::encode_float_model(m));
  auto r = format::decode(a.span(), kPresetF405, format::ModelKind::float32);
  ASSERT_TRUE(r.has_value()) << r.error().what();
  EXPECT_EQ(r->layers[0][0].weight.f32()[7], m.weight[0][0][7]);
  EXPECT_EQ(r->layers[1][6].bias.f32()[3], m.bias[1][6][3]);
}

TEST(NnFormat, BadMagicIsRejected) {
  auto f = f405_int8();
  f[0] = std::byte{'X'};
  const auto e = decode_error(f);
  EXPECT_EQ(e.code, ErrorCode::bad_magic);
  EXPECT_TRUE(contains(e, "magic")) << e.what();
}

TEST(NnFormat, UnknownVersionIsRejected) {
  auto f = f405_int8();
  f[8] = std::byte{2};
  const auto e = decode_error(f);
  EXPECT_EQ(e.code, ErrorCode::bad_version);
  EXPECT_TRUE(contains(e, "version 2")) << e.what();
}

TEST(NnFormat, TruncatedFileIsRejectedWithBothSizes) {
  auto f = f405_int8();
  const std::size_t full = f.size();
  f.resize(full - 100);
  const auto e = decode_error(f);
  EXPECT_EQ(e.code, ErrorCode::truncated);
  EXPECT_TRUE(contains(e, std::to_string(full).c_str())) << e.what();
  f.resize(10);
  EXPECT_EQ(decode_error(f).code, ErrorCode::truncated);
}

TEST(NnFormat, TrailingBytesAreRejected) {
  auto f = f405_int8();
  f.push_back(std::byte{0});
  EXPECT_EQ(decode_error(f).code, ErrorCode::trailing_bytes);
}

TEST(NnFormat, FlippedDataBitFailsTheCrc) {
  auto f = f405_int8();
  f[f.size() / 2] ^= std::byte{0x10};
  const auto e = decode_error(f);
  EXPECT_EQ(e.code, ErrorCode::crc_mismatch);
  EXPECT_TRUE(contains(e, "CRC-32")) << e.what();
}

TEST(NnFormat, ModelForAnotherPresetIsRejected) {
  const auto f = tools::encode_int8_model(tools::random_int8_model(kPresetF405, 1));
  const auto e = decode_error(f, kPresetPaper);
  EXPECT_EQ(e.code, ErrorCode::wrong_preset);
  EXPECT_TRUE(contains(e, "'f405'") && contains(e, "'paper'")) << e.what();
}

TEST(NnFormat, TopologyThatDiffersFromThePresetIsRejected) {
  auto f = f405_int8();
  const uint16_t wrong = 128;
  std::memcpy(f.data() + 48, &wrong, 2);  // dense_widths[0]
  fix_crc(f);
  const auto e = decode_error(f);
  EXPECT_EQ(e.code, ErrorCode::topology_mismatch);
  EXPECT_TRUE(contains(e, "dense_widths[0] is 128")) << e.what();
}

TEST(NnFormat, TensorShapeMismatchNamesTheTensor) {
  auto f = f405_int8();
  const std::size_t at = entry_of(f, "rot.fc2.weight");
  const uint32_t wrong = 31;
  std::memcpy(f.data() + at + 44, &wrong, 4);
  fix_crc(f);
  const auto e = decode_error(f);
  EXPECT_EQ(e.code, ErrorCode::shape_mismatch);
  EXPECT_TRUE(contains(e, "rot.fc2.weight") && contains(e, "[31,96]") && contains(e, "[32,96]"))
      << e.what();
}

TEST(NnFormat, NaNInFloatWeightsIsRejected) {
  tools::FloatModel m = tools::random_float_model(kPresetF405, 2);
  m.weight[0][3][1234] = std::numeric_limits<float>::quiet_NaN();
  const auto e = decode_error(tools::encode_float_model(m));
  EXPECT_EQ(e.code, ErrorCode::non_finite);
  EXPECT_TRUE(contains(e, "pos.fc1.weight") && contains(e, "1234") && contains(e, "NaN")) << e.what();
  m.weight[0][3][1234] = 0.0f;
  m.bias[1][6][2] = std::numeric_limits<float>::infinity();
  const auto e2 = decode_error(tools::encode_float_model(m));
  EXPECT_EQ(e2.code, ErrorCode::non_finite);
  EXPECT_TRUE(contains(e2, "rot.head.bias") && contains(e2, "Inf")) << e2.what();
}

TEST(NnFormat, NonPositiveScaleIsRejected) {
  tools::Int8Model m = tools::random_int8_model(kPresetF405, 2);
  m.weight_scale[0][1][3] = 0.0f;
  const auto e = decode_error(tools::encode_int8_model(m));
  EXPECT_EQ(e.code, ErrorCode::bad_quant);
  EXPECT_TRUE(contains(e, "pos.conv2.weight") && contains(e, "scale[3]")) << e.what();
}

TEST(NnFormat, AsymmetricWeightValueIsRejected) {
  tools::Int8Model m = tools::random_int8_model(kPresetF405, 2);
  m.weight[1][0][5] = -128;
  const auto e = decode_error(tools::encode_int8_model(m));
  EXPECT_EQ(e.code, ErrorCode::value_out_of_range);
  EXPECT_TRUE(contains(e, "rot.conv1.weight")) << e.what();
}

TEST(NnFormat, MissingAndUnknownTensorsAreRejected) {
  auto f = f405_float();
  const std::size_t at = entry_of(f, "pos.fc3.bias");
  std::memcpy(f.data() + at, "pos.fc9.bias", 13);
  fix_crc(f);
  const auto e = decode_error(f);
  EXPECT_EQ(e.code, ErrorCode::bad_tensor_table);
  EXPECT_TRUE(contains(e, "pos.fc9.bias")) << e.what();
  // Drop the last table entry: the tensor it described is then missing.
  auto g = f405_float();
  uint16_t n = 0;
  std::memcpy(&n, g.data() + 34, 2);
  --n;
  std::memcpy(g.data() + 34, &n, 2);
  fix_crc(g);
  const auto e2 = decode_error(g);
  EXPECT_EQ(e2.code, ErrorCode::bad_tensor_table);
  EXPECT_TRUE(contains(e2, "missing tensor")) << e2.what();
}

TEST(NnFormat, DataOutsideTheFileIsRejected) {
  auto f = f405_int8();
  const std::size_t at = entry_of(f, "pos.conv3.weight");
  const auto big = static_cast<uint32_t>(f.size());
  std::memcpy(f.data() + at + 60, &big, 4);
  fix_crc(f);
  const auto e = decode_error(f);
  EXPECT_EQ(e.code, ErrorCode::bad_data_range);
  EXPECT_TRUE(contains(e, "pos.conv3.weight")) << e.what();
}

TEST(NnFormat, WrongKindForTheEngineIsRejected) {
  tools::AlignedBytes a = tools::to_aligned(f405_float());
  auto r = format::decode(a.span(), kPresetF405, format::ModelKind::int8);
  ASSERT_FALSE(r.has_value());
  EXPECT_EQ(r.error().code, ErrorCode::bad_kind);
}

TEST(NnFormat, MisalignedBufferIsRejected) {
  const auto f = f405_int8();
  tools::AlignedBytes a(f.size() + 1);
  std::memcpy(a.data() + 1, f.data(), f.size());
  auto r = format::decode(std::span<const std::byte>(a.data() + 1, f.size()), kPresetF405);
  ASSERT_FALSE(r.has_value());
  EXPECT_EQ(r.error().code, ErrorCode::misaligned_buffer);
}

TEST(NnFormat, RandomHeaderAndTableCorruptionsNeverCrash) {
  // Under ASan this checks that no field value makes the reader touch memory outside the file.
  const auto good = f405_int8();
  std::mt19937 rng(1234);
  const std::size_t meta = format::kHeaderBytes + 41 * format::kTensorEntryBytes;
  std::uniform_int_distribution<std::size_t> pos(0, meta - 1);
  std::uniform_int_distribution<int> byte(0, 255);
  int rejected = 0;
  constexpr int kRounds = 60;
  for (int round = 0; round < kRounds; ++round) {
    auto f = good;
    const int edits = 1 + round % 4;
    for (int e = 0; e < edits; ++e) f[pos(rng)] = static_cast<std::byte>(byte(rng));
    fix_crc(f);
    tools::AlignedBytes a = tools::to_aligned(f);
    auto r = format::decode(a.span(), kPresetF405);
    if (!r) {
      ++rejected;
      EXPECT_GT(std::strlen(r.error().what()), 10u);
    }
  }
  EXPECT_GT(rejected, kRounds / 2);  // most random edits break something the reader checks
}
