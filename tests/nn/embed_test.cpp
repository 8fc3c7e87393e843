// mtrl-embed output (generated at build time from mtrl-random-model) compiles, is aligned, and
// decodes in place to the model it was made from.
#include <gtest/gtest.h>

#include <cstdio>
#include <cstring>

#include "nn/tools/tools.hpp"
#include "tests/nn/embedded_f405.hpp"  // generated: kF405Test, kF405TestBytes

using namespace canopy::nn;

TEST(NnEmbed, EmbeddedArrayIsTheModelFileAndDecodesInPlace) {
  static_assert(alignof(decltype(embedded::kF405Test)) >= 1);
  EXPECT_EQ(reinterpret_cast<uintptr_t>(embedded::kF405Test) % format::kDataAlignment, 0u);
  const std::vector<std::byte> want = tools::encode_int8_model(tools::random_int8_model(kPresetF405, 9));
  ASSERT_EQ(embedded::kF405TestBytes, want.size());
  EXPECT_EQ(std::memcmp(embedded::kF405Test, want.data(), want.size()), 0);
  auto view = format::decode(std::as_bytes(std::span(embedded::kF405Test)), kPresetF405,
                             format::ModelKind::int8);
  ASSERT_TRUE(view.has_value()) << view.error().what();
  // Tensors point into the array itself (no copy).
  const auto* w = reinterpret_cast<const unsigned char*>(view->layers[0][0].weight.data);
  EXPECT_GE(w, embedded::kF405Test);
  EXPECT_LT(w, embedded::kF405Test + embedded::kF405TestBytes);
}

TEST(NnEmbed, HeaderTextDeclaresSizeAndAlignment) {
  const std::byte bytes[3] = {std::byte{1}, std::byte{0xab}, std::byte{255}};
  const std::string h = tools::embed_header(bytes, "Tiny", "tiny.mtrl");
  EXPECT_NE(h.find("inline constexpr std::size_t kTinyBytes = 3;"), std::string::npos) << h;
  EXPECT_NE(h.find("alignas(16) inline constexpr unsigned char kTiny[kTinyBytes]"), std::string::npos) << h;
  EXPECT_NE(h.find("0x01,0xab,0xff,"), std::string::npos) << h;
}

// The header quotes the model's own CRC (its trailer), which differs between models; the CRC
// over the whole file, trailer included, is one constant for every file and says nothing.
TEST(NnEmbed, HeaderQuotesEachModelsOwnCrc) {
  uint32_t quoted[2] = {};
  for (int i = 0; i < 2; ++i) {
    const std::vector<std::byte> m = tools::encode_int8_model(tools::random_int8_model(kPresetF405, 9 + i));
    ASSERT_GT(m.size(), format::kCrcBytes);
    uint32_t trailer = 0;
    for (std::size_t b = 0; b < format::kCrcBytes; ++b) {
      trailer |= static_cast<uint32_t>(m[m.size() - format::kCrcBytes + b]) << (8 * b);   // little-endian
    }
    EXPECT_EQ(tools::model_crc(m), trailer);
    const std::string h = tools::embed_header(m, "M", "m.mtrl");
    char want[64];
    std::snprintf(want, sizeof want, "bytes, CRC-32 0x%08x). Do not edit.", static_cast<unsigned>(trailer));
    EXPECT_NE(h.substr(0, h.find('\n')).find(want), std::string::npos) << h.substr(0, h.find('\n'));
    EXPECT_EQ(format::crc32(m), 0x2144df1cu);   // the residue: why the whole file's CRC is no check
    quoted[i] = trailer;
  }
  EXPECT_NE(quoted[0], quoted[1]);
  const std::byte tiny[3] = {std::byte{1}, std::byte{2}, std::byte{3}};
  EXPECT_EQ(tools::model_crc(tiny), 0u);
}

TEST(NnEmbed, LongFileAndSymbolNamesAreKeptWhole) {
  const std::byte bytes[1] = {std::byte{7}};
  const std::string source(300, 'm');
  const std::string name(200, 'N');
  const std::string h = tools::embed_header(bytes, name, source);
  EXPECT_NE(h.find("from " + source + " (1 bytes"), std::string::npos);
  EXPECT_NE(h.find("\nnamespace canopy::nn::embedded {\n\ninline constexpr std::size_t k" + name + "Bytes = 1;\n"),
            std::string::npos);
  EXPECT_NE(h.find("inline constexpr unsigned char k" + name + "[k" + name + "Bytes] = {\n  0x07,\n"),
            std::string::npos);
}
