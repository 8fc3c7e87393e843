#include "firmware/params/params.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <string>

#include "tests/unit/params/memory_storage.hpp"

namespace {
using namespace canopy::params;
using canopy::test::MemoryStorage;

// Two groups, declared the way owning modules declare theirs.
constexpr const char* kModes[] = {"RATE", "ANGLE", "ALT_HOLD"};
constexpr ParamDef kRateGroup[] = {
    float_param("rate_roll_p", 0.15f, 0.0f, 1.0f, "", "roll rate P gain"),
    float_param("rate_roll_i", 0.2f, 0.0f, 2.0f, "", "roll rate I gain"),
    int_param("loop_rate", 1000, 100, 8000, "Hz", "gyro loop rate"),
};
constexpr ParamDef kVehicleGroup[] = {
    bool_param("airmode", true, "keep authority at zero throttle"),
    enum_param("mode_default", 1, kModes, "mode after arming"),
    int_param("arm_delay", 500, 0, 5000, "ms", "hold time before arming"),
};
static_assert(check_group(kRateGroup) == DefError::kNone);
static_assert(check_group(kVehicleGroup) == DefError::kNone);

ParamStore make_store() {
  ParamStore s;
  EXPECT_TRUE(s.add_group(kRateGroup));
  EXPECT_TRUE(s.add_group(kVehicleGroup));
  return s;
}

std::string text_of(const ParamStore& s, std::string_view name) {
  char buf[kValueTextSize];
  s.to_string(*s.index_of(name), buf);
  return buf;
}

TEST(ParamDefs, ConstexprChecksCatchBadDefinitions) {
  static_assert(check_def(int_param("x", 5, 0, 10, "", "")) == DefError::kNone);
  static_assert(check_def(int_param("x", 11, 0, 10, "", "")) == DefError::kDefaultOutOfRange);
  static_assert(check_def(int_param("x", 0, 10, 0, "", "")) == DefError::kBadRange);
  static_assert(check_def(int_param("a_name_longer_than_16", 0, 0, 1, "", "")) == DefError::kBadName);
  static_assert(check_def(int_param("exactly_16_chars", 0, 0, 1, "", "")) == DefError::kNone);
  static_assert(check_def(int_param("Bad Name", 0, 0, 1, "", "")) == DefError::kBadName);
  static_assert(check_def(float_param("f", 0.5f, 0.0f, 1.0f, "", "")) == DefError::kNone);
  static_assert(check_def(float_param("f", 2.0f, 0.0f, 1.0f, "", "")) == DefError::kDefaultOutOfRange);
  constexpr ParamDef dup[] = {int_param("a", 0, 0, 1, "", ""), int_param("a", 0, 0, 1, "", "")};
  static_assert(check_group(dup) == DefError::kDuplicateName);
  EXPECT_EQ(check_def(float_param("f", 0.0f, 0.0f, std::numeric_limits<float>::infinity(), "", "")),
            DefError::kBadRange);
}

TEST(ParamStore, GroupsRegisterAndDefaultsApply) {
  ParamStore s = make_store();
  EXPECT_EQ(s.size(), 6u);
  EXPECT_EQ(s.group_count(), 2u);
  EXPECT_FLOAT_EQ(*s.get_float("rate_roll_p"), 0.15f);
  EXPECT_EQ(*s.get_int("loop_rate"), 1000);
  EXPECT_TRUE(*s.get_bool("airmode"));
  EXPECT_EQ(*s.get_enum("mode_default"), 1);
  EXPECT_EQ(s.def(*s.index_of("arm_delay")).units, std::string("ms"));
}

TEST(ParamStore, DuplicateAcrossGroupsOrBadDefinitionRejectedAtomically) {
  ParamStore s = make_store();
  constexpr ParamDef clash[] = {int_param("fresh", 0, 0, 1, "", ""),
                                int_param("loop_rate", 0, 0, 1, "", "")};
  EXPECT_EQ(s.add_group(clash).error(), Error::kDuplicateName);
  EXPECT_EQ(s.last_failed_name(), "loop_rate");
  EXPECT_EQ(s.find("fresh"), nullptr);  // nothing from the failed group was added
  const ParamDef bad[] = {int_param("worse", 9, 0, 1, "", "")};
  EXPECT_EQ(s.add_group(bad).error(), Error::kBadDefinition);
  EXPECT_EQ(s.last_def_error(), DefError::kDefaultOutOfRange);
  EXPECT_EQ(s.size(), 6u);
}

TEST(ParamStore, CapacityLimitsAreErrorsNotCrashes) {
  ParamStore s;
  constexpr ParamDef one[] = {int_param("p", 0, 0, 1, "", "")};
  for (std::size_t g = 0; g < kMaxGroups; ++g) {
    // same table twice is a duplicate; use empty groups to fill the group slots
    EXPECT_TRUE(s.add_group(g == 0 ? std::span<const ParamDef>(one) : std::span<const ParamDef>{}));
  }
  EXPECT_EQ(s.add_group({}).error(), Error::kTooManyGroups);

  static char names[kMaxParams + 1][8];
  static ParamDef many[kMaxParams + 1];
  for (std::size_t i = 0; i <= kMaxParams; ++i) {
    std::snprintf(names[i], sizeof names[i], "p%03zu", i);
    many[i] = int_param(names[i], 0, 0, 1, "", "");
  }
  ParamStore t;
  EXPECT_EQ(t.add_group(many).error(), Error::kTooManyParams);
  EXPECT_TRUE(t.add_group(std::span<const ParamDef>(many, kMaxParams)));
  EXPECT_EQ(t.size(), kMaxParams);
}

TEST(ParamStore, SetRefusesOutOfRangeWithoutClamping) {
  ParamStore s = make_store();
  EXPECT_EQ(s.set_float("rate_roll_p", 1.5f).error(), Error::kOutOfRange);
  EXPECT_FLOAT_EQ(*s.get_float("rate_roll_p"), 0.15f);  // unchanged, not clamped to 1.0
  EXPECT_EQ(s.set_int("loop_rate", 99).error(), Error::kOutOfRange);
  EXPECT_EQ(*s.get_int("loop_rate"), 1000);
  EXPECT_TRUE(s.set_int("loop_rate", 8000));
  EXPECT_EQ(*s.get_int("loop_rate"), 8000);
  EXPECT_EQ(s.set_enum("mode_default", 3).error(), Error::kOutOfRange);
}

TEST(ParamStore, UnknownWrongTypeAndNonFiniteAreNamedErrors) {
  ParamStore s = make_store();
  EXPECT_EQ(s.get_int("no_such").error(), Error::kUnknownName);
  EXPECT_EQ(s.set_int("no_such", 1).error(), Error::kUnknownName);
  EXPECT_EQ(s.get_int("rate_roll_p").error(), Error::kWrongType);
  EXPECT_EQ(s.set_float("loop_rate", 1.0f).error(), Error::kWrongType);
  EXPECT_EQ(s.set_float("rate_roll_p", std::nanf("")).error(), Error::kNotFinite);
  EXPECT_EQ(s.set_float("rate_roll_p", std::numeric_limits<float>::infinity()).error(),
            Error::kNotFinite);
  EXPECT_EQ(s.get_int("a_name_that_is_way_too_long_for_a_param").error(), Error::kUnknownName);
}

TEST(ParamStore, HandlesGiveTypedHotPathAccess) {
  ParamStore s = make_store();
  auto h = s.handle("rate_roll_p", Type::kFloat);
  ASSERT_TRUE(h);
  EXPECT_EQ(s.handle("rate_roll_p", Type::kInt32).error(), Error::kWrongType);
  const uint32_t gen = s.generation();
  ASSERT_TRUE(s.set_float("rate_roll_p", 0.3f));
  EXPECT_GT(s.generation(), gen);
  EXPECT_FLOAT_EQ(s.get_float(*h), 0.3f);
  auto hl = s.handle("loop_rate", Type::kInt32);
  ASSERT_TRUE(hl);
  EXPECT_EQ(s.get_int(*hl), 1000);
}

TEST(ParamStore, FromStringParsesEachTypeStrictly) {
  ParamStore s = make_store();
  EXPECT_TRUE(s.from_string("loop_rate", "2000"));
  EXPECT_EQ(*s.get_int("loop_rate"), 2000);
  EXPECT_TRUE(s.from_string("loop_rate", "0x1F40"));
  EXPECT_EQ(*s.get_int("loop_rate"), 8000);
  EXPECT_EQ(s.from_string("loop_rate", "12abc").error(), Error::kParse);
  EXPECT_EQ(s.from_string("loop_rate", "").error(), Error::kParse);
  EXPECT_EQ(s.from_string("loop_rate", "99999999999").error(), Error::kOutOfRange);
  EXPECT_TRUE(s.from_string("rate_roll_p", " 0.25 "));
  EXPECT_FLOAT_EQ(*s.get_float("rate_roll_p"), 0.25f);
  EXPECT_TRUE(s.from_string("rate_roll_p", "5e-2"));
  EXPECT_FLOAT_EQ(*s.get_float("rate_roll_p"), 0.05f);
  EXPECT_EQ(s.from_string("rate_roll_p", "nan").error(), Error::kNotFinite);
  EXPECT_EQ(s.from_string("rate_roll_p", "inf").error(), Error::kNotFinite);
  EXPECT_EQ(s.from_string("rate_roll_p", "1e99").error(), Error::kOutOfRange);
  EXPECT_EQ(s.from_string("rate_roll_p", "0.1.2").error(), Error::kParse);
  EXPECT_TRUE(s.from_string("airmode", "off"));
  EXPECT_FALSE(*s.get_bool("airmode"));
  EXPECT_TRUE(s.from_string("airmode", "ON"));
  EXPECT_EQ(s.from_string("airmode", "maybe").error(), Error::kParse);
  EXPECT_TRUE(s.from_string("mode_default", "alt_hold"));
  EXPECT_EQ(*s.get_enum("mode_default"), 2);
  EXPECT_TRUE(s.from_string("mode_default", "0"));
  EXPECT_EQ(*s.get_enum("mode_default"), 0);
  EXPECT_EQ(s.from_string("mode_default", "HOVER").error(), Error::kParse);
  EXPECT_EQ(s.from_string("mode_default", "7").error(), Error::kOutOfRange);
  EXPECT_EQ(s.from_string("nope", "1").error(), Error::kUnknownName);
}

TEST(ParamStore, ToStringShowsValuesAsUsersTypeThem) {
  ParamStore s = make_store();
  EXPECT_EQ(text_of(s, "rate_roll_p"), "0.15");
  EXPECT_EQ(text_of(s, "loop_rate"), "1000");
  EXPECT_EQ(text_of(s, "airmode"), "ON");
  EXPECT_EQ(text_of(s, "mode_default"), "ANGLE");
  char buf[64];
  s.range_to_string(*s.index_of("loop_rate"), buf);
  EXPECT_STREQ(buf, "[100, 8000] Hz");
  s.range_to_string(*s.index_of("mode_default"), buf);
  EXPECT_STREQ(buf, "RATE, ANGLE, ALT_HOLD");
  // Text round trip for every parameter.
  ASSERT_TRUE(s.set_float("rate_roll_i", 1.2345f));
  for (std::size_t i = 0; i < s.size(); ++i) {
    char t[kValueTextSize];
    s.to_string(i, t);
    EXPECT_TRUE(s.from_string(s.def(i).name, t)) << s.def(i).name << " " << t;
  }
  EXPECT_FLOAT_EQ(*s.get_float("rate_roll_i"), 1.2345f);
}

TEST(ParamStore, ExplainNamesTheProblem) {
  ParamStore s = make_store();
  char msg[128];
  auto e = s.from_string("rate_roll_p", "9999");
  ASSERT_FALSE(e);
  s.explain(e.error(), "rate_roll_p", "9999", msg);
  EXPECT_STREQ(msg, "rate_roll_p: 9999 out of range [0, 1]");
  s.explain(Error::kUnknownName, "bogus", "1", msg);
  EXPECT_STREQ(msg, "unknown parameter 'bogus'");
  s.explain(Error::kParse, "mode_default", "HOVER", msg);
  EXPECT_STREQ(msg, "mode_default: 'HOVER' is not one of RATE, ANGLE, ALT_HOLD");
  s.explain(Error::kParse, "loop_rate", "fast", msg);
  EXPECT_STREQ(msg, "loop_rate: 'fast' is not a valid int32");
  s.explain(Error::kNotFinite, "rate_roll_p", "nan", msg);
  EXPECT_STREQ(msg, "rate_roll_p: 'nan' is not a finite number");
}

TEST(Crc32, MatchesTheStandardCheckValue) {
  const char* check = "123456789";
  EXPECT_EQ(crc32(std::as_bytes(std::span<const char>(check, 9))), 0xCBF43926u);
  // Incremental equals one-shot.
  uint32_t st = 0xFFFFFFFFu;
  st = crc32_update(st, std::as_bytes(std::span<const char>(check, 4)));
  st = crc32_update(st, std::as_bytes(std::span<const char>(check + 4, 5)));
  EXPECT_EQ(crc32_final(st), 0xCBF43926u);
}

TEST(ParamPersistence, SaveLoadRoundTrip) {
  MemoryStorage mem(1024);
  ParamStore a = make_store();
  ASSERT_TRUE(a.set_float("rate_roll_p", 0.42f));
  ASSERT_TRUE(a.set_int("loop_rate", 4000));
  ASSERT_TRUE(a.set_bool("airmode", false));
  ASSERT_TRUE(a.set_enum("mode_default", 2));
  ASSERT_TRUE(a.save(mem));
  ParamStore b = make_store();
  const LoadReport r = b.load(mem);
  EXPECT_EQ(r.status, LoadStatus::kLoaded);
  EXPECT_FALSE(r.used_defaults);
  EXPECT_EQ(r.applied, 6u);
  EXPECT_EQ(r.unknown, 0u);
  EXPECT_FLOAT_EQ(*b.get_float("rate_roll_p"), 0.42f);
  EXPECT_EQ(*b.get_int("loop_rate"), 4000);
  EXPECT_FALSE(*b.get_bool("airmode"));
  EXPECT_EQ(*b.get_enum("mode_default"), 2);
  // Header magic is the documented "CNPY".
  EXPECT_EQ(std::memcmp(mem.bytes().data(), "CNPY", 4), 0);
}

TEST(ParamPersistence, ErasedStorageLoadsDefaultsAndSaysSo) {
  MemoryStorage mem(512);
  ParamStore s = make_store();
  ASSERT_TRUE(s.set_int("loop_rate", 2000));
  const LoadReport r = s.load(mem);
  EXPECT_EQ(r.status, LoadStatus::kEmpty);
  EXPECT_TRUE(r.used_defaults);
  EXPECT_EQ(*s.get_int("loop_rate"), 1000);
}

TEST(ParamPersistence, AnySingleBitFlipFallsBackToDefaultsWithReason) {
  MemoryStorage mem(512);
  ParamStore a = make_store();
  ASSERT_TRUE(a.set_int("arm_delay", 1234));
  ASSERT_TRUE(a.save(mem));
  const auto pristine = mem.bytes();
  for (std::size_t byte = 0; byte < a.image_bytes(); ++byte) {
    for (unsigned bit = 0; bit < 8; bit += 3) {
      mem.bytes() = pristine;
      mem.flip_bit(byte, bit);
      ParamStore b = make_store();
      const LoadReport r = b.load(mem);
      ASSERT_NE(r.status, LoadStatus::kLoaded) << "flip at byte " << byte << " bit " << bit;
      EXPECT_TRUE(r.used_defaults);
      EXPECT_EQ(*b.get_int("arm_delay"), 500);
    }
  }
  // A payload flip is a CRC mismatch specifically.
  mem.bytes() = pristine;
  mem.flip_bit(kHeaderBytes + 3, 1);
  ParamStore b = make_store();
  EXPECT_EQ(b.load(mem).status, LoadStatus::kCrcMismatch);
  EXPECT_STRNE(to_string(LoadStatus::kCrcMismatch), "");
}

TEST(ParamPersistence, TruncatedImageIsDetected) {
  MemoryStorage big(512);
  ParamStore a = make_store();
  ASSERT_TRUE(a.save(big));
  // Storage smaller than the image the header describes.
  MemoryStorage small(a.image_bytes() - kRecordBytes);
  std::memcpy(small.bytes().data(), big.bytes().data(), small.size());
  ParamStore b = make_store();
  EXPECT_EQ(b.load(small).status, LoadStatus::kTruncated);
  // Storage too small even for a header.
  MemoryStorage tiny(8);
  EXPECT_EQ(b.load(tiny).status, LoadStatus::kTruncated);
  // An interrupted save (last records never written) fails the CRC.
  MemoryStorage partial(512);
  std::memcpy(partial.bytes().data(), big.bytes().data(), a.image_bytes() - kRecordBytes);
  EXPECT_EQ(b.load(partial).status, LoadStatus::kCrcMismatch);
}

// Re-seal an image with a different layout version (valid CRC), as a newer firmware would write.
void rewrite_version(MemoryStorage& mem, uint16_t version) {
  auto& d = mem.bytes();
  d[4] = static_cast<std::byte>(version & 0xFF);
  d[5] = static_cast<std::byte>(version >> 8);
  const std::size_t payload = std::to_integer<std::size_t>(d[8]) | (std::to_integer<std::size_t>(d[9]) << 8);
  uint32_t st = crc32_update(0xFFFFFFFFu, std::span<const std::byte>(d.data(), 12));
  st = crc32_update(st, std::span<const std::byte>(d.data() + kHeaderBytes, payload));
  const uint32_t crc = crc32_final(st);
  for (int i = 0; i < 4; ++i) d[12 + static_cast<std::size_t>(i)] = static_cast<std::byte>((crc >> (8 * i)) & 0xFF);
}

TEST(ParamPersistence, LayoutVersionBumpFallsBackToDefaults) {
  MemoryStorage mem(512);
  ParamStore a = make_store();
  ASSERT_TRUE(a.set_int("loop_rate", 2000));
  ASSERT_TRUE(a.save(mem));
  rewrite_version(mem, kLayoutVersion + 1);
  ParamStore b = make_store();
  const LoadReport r = b.load(mem);
  EXPECT_EQ(r.status, LoadStatus::kVersionMismatch);
  EXPECT_EQ(r.stored_version, kLayoutVersion + 1);
  EXPECT_EQ(*b.get_int("loop_rate"), 1000);
  rewrite_version(mem, kLayoutVersion);  // same bytes, right version: loads again
  EXPECT_EQ(b.load(mem).status, LoadStatus::kLoaded);
  EXPECT_EQ(*b.get_int("loop_rate"), 2000);
}

TEST(ParamPersistence, UnknownStoredNamesReportedAndSkipped) {
  MemoryStorage mem(1024);
  ParamStore older;  // a firmware that had an extra, since removed, parameter
  constexpr ParamDef legacy[] = {int_param("old_feature", 7, 0, 10, "", ""),
                                 int_param("loop_rate", 2000, 100, 8000, "Hz", "")};
  ASSERT_TRUE(older.add_group(legacy));
  ASSERT_TRUE(older.save(mem));
  ParamStore now = make_store();
  const LoadReport r = now.load(mem);
  EXPECT_EQ(r.status, LoadStatus::kLoaded);
  EXPECT_EQ(r.applied, 1u);
  EXPECT_EQ(r.unknown, 1u);
  ASSERT_EQ(r.unknown_listed, 1u);
  EXPECT_STREQ(r.unknown_names[0].data(), "old_feature");
  EXPECT_EQ(*now.get_int("loop_rate"), 2000);  // known names still load
  EXPECT_FLOAT_EQ(*now.get_float("rate_roll_p"), 0.15f);
}

TEST(ParamPersistence, StoredValueOutOfTodaysRangeOrTypeIsRejected) {
  MemoryStorage mem(1024);
  ParamStore older;
  constexpr ParamDef wide[] = {int_param("loop_rate", 16000, 100, 32000, "Hz", ""),
                               int_param("rate_roll_p", 1, 0, 1, "", "")};  // was an int once
  ASSERT_TRUE(older.add_group(wide));
  ASSERT_TRUE(older.save(mem));
  ParamStore now = make_store();
  const LoadReport r = now.load(mem);
  EXPECT_EQ(r.status, LoadStatus::kLoaded);
  EXPECT_EQ(r.rejected, 2u);
  EXPECT_EQ(*now.get_int("loop_rate"), 1000);
  EXPECT_FLOAT_EQ(*now.get_float("rate_roll_p"), 0.15f);
}

TEST(ParamPersistence, StorageFaultsAreReported) {
  ParamStore s = make_store();
  MemoryStorage small(s.image_bytes() - 1);
  EXPECT_EQ(s.save(small).error(), Error::kStorageTooSmall);
  MemoryStorage mem(512);
  mem.fail_writes = true;
  EXPECT_EQ(s.save(mem).error(), Error::kStorageIo);
  mem.fail_writes = false;
  ASSERT_TRUE(s.save(mem));
  mem.fail_reads = true;
  EXPECT_EQ(s.load(mem).status, LoadStatus::kReadError);
}

TEST(ParamStore, ResetToDefaultsRestoresEverything) {
  ParamStore s = make_store();
  ASSERT_TRUE(s.set_int("loop_rate", 2000));
  EXPECT_FALSE(s.is_default(*s.index_of("loop_rate")));
  s.reset_to_defaults();
  for (std::size_t i = 0; i < s.size(); ++i) EXPECT_TRUE(s.is_default(i));
}

}  // namespace

// ---- declared once, bound to a settings struct ----
namespace bound {
struct Settings {
  float gain = 0.0f;
  int32_t rate = 0;
  bool on = false;
  int32_t frame = 0;
};
inline constexpr const char* kFrames[] = {"world", "heading"};
inline constexpr auto kTable = canopy::params::table<Settings>({
    canopy::params::field(&Settings::gain, "b_gain", 0.5f, 0.0f, 2.0f, "", "a gain"),
    canopy::params::field(&Settings::rate, "b_rate", 100, 10, 1000, "Hz", "a rate"),
    canopy::params::field(&Settings::on, "b_on", true, "a switch"),
    canopy::params::enum_field(&Settings::frame, "b_frame", 1, kFrames, "a frame"),
});
static_assert(canopy::params::check_table(kTable));

TEST(ParamTable, ReadFillsEveryBoundMemberFromTheStore) {
  canopy::params::ParamStore ps;
  ASSERT_TRUE(ps.add_group(kTable.defs));
  Settings s;
  canopy::params::read(ps, kTable, s);
  EXPECT_FLOAT_EQ(s.gain, 0.5f);
  EXPECT_EQ(s.rate, 100);
  EXPECT_TRUE(s.on);
  EXPECT_EQ(s.frame, 1);
  ASSERT_TRUE(ps.set_float("b_gain", 1.25f));
  ASSERT_TRUE(ps.set_int("b_rate", 400));
  ASSERT_TRUE(ps.set_bool("b_on", false));
  ASSERT_TRUE(ps.from_string("b_frame", "world"));
  canopy::params::read(ps, kTable, s);
  EXPECT_FLOAT_EQ(s.gain, 1.25f);
  EXPECT_EQ(s.rate, 400);
  EXPECT_FALSE(s.on);
  EXPECT_EQ(s.frame, 0);
}

TEST(ParamTable, IndexOfFindsARegisteredDefinitionByIdentityOnly) {
  canopy::params::ParamStore ps;
  ASSERT_TRUE(ps.add_group(kTable.defs));
  EXPECT_EQ(ps.index_of(&kTable.defs[2]), 2u);
  const canopy::params::ParamDef copy = kTable.defs[2];   // same name, another object
  EXPECT_EQ(ps.index_of(&copy), ps.size());
}

TEST(ParamTable, CheckTableRefusesAMemberOfTheWrongTypeOrABadDefinition) {
  // A float parameter bound to an int member cannot be written with field(); built by hand:
  canopy::params::Table<Settings, 1> wrong{};
  wrong.defs[0] = canopy::params::float_param("w_gain", 0.5f, 0.0f, 1.0f, "", "");
  wrong.i[0] = &Settings::rate;
  EXPECT_FALSE(canopy::params::check_table(wrong));
  canopy::params::Table<Settings, 1> bad_range{};
  bad_range.defs[0] = canopy::params::float_param("w_gain", 5.0f, 0.0f, 1.0f, "", "");
  bad_range.f[0] = &Settings::gain;
  EXPECT_FALSE(canopy::params::check_table(bad_range));
  canopy::params::Table<Settings, 1> none{};
  none.defs[0] = canopy::params::float_param("w_gain", 0.5f, 0.0f, 1.0f, "", "");
  EXPECT_FALSE(canopy::params::check_table(none));
}
}  // namespace bound
