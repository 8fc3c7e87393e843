#include "firmware/topics/topics.hpp"

#include <gtest/gtest.h>

#include <atomic>
#include <cstring>
#include <set>
#include <string>
#include <thread>

namespace {
using namespace canopy::topics;

// The same behaviour whichever context a topic is published from (plain copies for
// Context::kTask, the seqlock for Context::kIsr).
template <Context C>
struct In {
  static constexpr Context kContext = C;
};
template <typename P>
class TopicIn : public ::testing::Test {};
using Contexts = ::testing::Types<In<Context::kTask>, In<Context::kIsr>>;
TYPED_TEST_SUITE(TopicIn, Contexts);

TYPED_TEST(TopicIn, SubscriberSeesNothingBeforeTheFirstPublish) {
  Topic<VehicleAttitude, TypeParam::kContext> t;
  Subscription<VehicleAttitude, TypeParam::kContext> sub(t);
  VehicleAttitude out{};
  out.timestamp = 42;
  EXPECT_EQ(t.generation(), 0u);
  EXPECT_FALSE(sub.updated());
  EXPECT_FALSE(sub.update(&out));
  EXPECT_FALSE(sub.copy(&out));
  EXPECT_EQ(out.timestamp, 42u);   // untouched
}

TYPED_TEST(TopicIn, UpdateReturnsTrueOncePerPublish) {
  Topic<VehicleRatesSetpoint, TypeParam::kContext> t;
  Subscription<VehicleRatesSetpoint, TypeParam::kContext> sub(t);
  VehicleRatesSetpoint msg{};
  msg.timestamp = 1000;
  msg.roll = 0.5f;
  t.publish(msg);
  EXPECT_EQ(t.generation(), 1u);
  VehicleRatesSetpoint out{};
  ASSERT_TRUE(sub.update(&out));
  EXPECT_EQ(out.timestamp, 1000u);
  EXPECT_EQ(out.roll, 0.5f);
  EXPECT_FALSE(sub.update(&out));   // no news
  EXPECT_TRUE(sub.copy(&out));      // copy ignores news
  msg.timestamp = 2000;
  t.publish(msg);
  t.publish(msg);
  EXPECT_EQ(t.generation(), 3u);
  EXPECT_TRUE(sub.update(&out));    // two publishes are one piece of news: the latest
  EXPECT_EQ(sub.last_generation(), 3u);
  EXPECT_FALSE(sub.update(&out));
}

TYPED_TEST(TopicIn, SubscribersAreIndependent) {
  Topic<SensorMag, TypeParam::kContext> t;
  Subscription<SensorMag, TypeParam::kContext> a(t), b(t);
  t.publish(SensorMag{1, 0.1f, 0.2f, 0.3f});
  SensorMag out{};
  EXPECT_TRUE(a.update(&out));
  EXPECT_TRUE(b.updated());
  EXPECT_FALSE(a.updated());
  EXPECT_TRUE(b.update(&out));
}

TYPED_TEST(TopicIn, PublishCopiesTheMessage) {
  Topic<ActuatorMotors, TypeParam::kContext> t;
  ActuatorMotors msg{};
  msg.timestamp = 5;
  msg.control[3] = 0.75f;
  msg.count = 4;
  t.publish(msg);
  msg.control[3] = 0.0f;   // the publisher's buffer changes after publishing
  ActuatorMotors out{};
  ASSERT_NE(t.read(out), 0u);
  EXPECT_EQ(out.control[3], 0.75f);
  EXPECT_EQ(out.count, 4);
  out.control[3] = 9.0f;   // and a reader's copy is its own
  ActuatorMotors again{};
  t.read(again);
  EXPECT_EQ(again.control[3], 0.75f);
}

TYPED_TEST(TopicIn, SubscriptionDataKeepsTheSeedUntilTheFirstMessageThenTheLatest) {
  Topic<VehicleStatus, TypeParam::kContext> t;
  VehicleStatus seed{};
  seed.nav_state = 1;
  t.seed(seed);
  EXPECT_EQ(t.generation(), 0u) << "a seed is no publish";
  VehicleStatus out{};
  out.nav_state = 9;
  EXPECT_EQ(t.read(out), 0u);
  EXPECT_EQ(out.nav_state, 9) << "read() still says never published";
  SubscriptionData<VehicleStatus, TypeParam::kContext> d(t);
  EXPECT_FALSE(d.published());
  EXPECT_EQ(d.get().nav_state, 1);
  EXPECT_FALSE(d.update());
  VehicleStatus m{};
  m.nav_state = 4;
  t.publish(m);
  EXPECT_EQ(d.get().nav_state, 4);
  EXPECT_TRUE(d.published());
  EXPECT_TRUE(d.update()) << "get() does not take the news";
  EXPECT_FALSE(d.update()) << "no news since";
  EXPECT_EQ(d.get().nav_state, 4);
  m.nav_state = 2;
  t.publish(m);
  EXPECT_EQ(d.get().nav_state, 2);
  EXPECT_TRUE(d.update());
  EXPECT_EQ(d.get().nav_state, 2);
}

// Every flight-core topic is published from the scheduler's tasks (no driver publishes one
// from an interrupt yet), and both kinds store the same bytes, which a RawTopic reads alike.
TEST(Topic, TaskAndIsrTopicsStoreTheSameBytes) {
  static_assert(Topic<SensorCombined>::kContext == Context::kTask);
  Topic<ActuatorMotors, Context::kTask> task;
  Topic<ActuatorMotors, Context::kIsr> isr;
  ActuatorMotors msg{};
  msg.timestamp = 77;
  msg.control[0] = 0.25f;
  msg.control[7] = -1.5f;
  msg.count = 8;
  msg.armed = true;
  for (int i = 0; i < 3; ++i) {
    task.publish(msg);
    isr.publish(msg);
  }
  std::byte a[sizeof(ActuatorMotors)], b[sizeof(ActuatorMotors)];
  EXPECT_EQ(task.raw().read(a), 3u);
  EXPECT_EQ(isr.raw().read(b), 3u);
  EXPECT_EQ(std::memcmp(a, b, sizeof(a)), 0);
  EXPECT_EQ(std::memcmp(a, &msg, sizeof(a)), 0);
  EXPECT_EQ(task.generation(), isr.generation());
}

TEST(Topic, PublishInPlaceCountsAsOnePublish) {
  Topic<ActuatorMotors> t;
  Subscription<ActuatorMotors> sub(t);
  t.publish_in_place([](ActuatorMotors& m) {
    m.timestamp = 9;
    m.control[1] = 0.5f;
    m.count = 4;
  });
  EXPECT_EQ(t.generation(), 1u);
  ActuatorMotors out{};
  ASSERT_TRUE(sub.update(&out));
  EXPECT_EQ(out.timestamp, 9u);
  EXPECT_EQ(out.control[1], 0.5f);
  EXPECT_EQ(out.control[0], 0.0f);   // never written: the topic starts zeroed
  EXPECT_FALSE(sub.update(&out));
  t.publish_in_place([](ActuatorMotors& m) { m.timestamp = 10; });
  ASSERT_TRUE(sub.update(&out));
  EXPECT_EQ(out.timestamp, 10u);
  EXPECT_EQ(out.control[1], 0.5f);   // fill writes what it writes; the rest is the last message's
}

// A reader's copy interrupted by a publish (an ISR on one core, another thread on the host):
// the reader sees the counter move and copies again; it never returns the torn copy.
TEST(SeqLock, PublishDuringACopyMakesTheReaderRetry) {
  SeqLock lock;
  alignas(8) uint32_t words[4] = {1, 1, 1, 1};
  lock.write_end(lock.write_begin());
  const uint32_t begin = lock.read_begin();
  uint32_t copy[4];
  copy[0] = words[0];
  copy[1] = words[1];
  // "Interrupt": a whole publish between the reader's halves.
  const uint32_t begun = lock.write_begin();
  for (uint32_t& w : words) w = 2;
  lock.write_end(begun);
  copy[2] = words[2];
  copy[3] = words[3];
  EXPECT_NE(copy[0], copy[3]);              // the copy is torn...
  EXPECT_FALSE(lock.read_valid(begin));     // ...and the lock says so
  const uint32_t again = lock.read_begin();
  EXPECT_TRUE(lock.read_valid(again));
  EXPECT_EQ(lock.generation(), 2u);
}

// A read that interrupts a publish (the publisher preempted mid-copy) cannot wait for it:
// it reports nothing new after a bounded number of tries and leaves the output alone.
TEST(SeqLock, ReadDuringAPublishGivesUpWithoutATornCopy) {
  SeqLock lock;
  alignas(8) Word words[sizeof(VehicleAttitude) / sizeof(Word)] = {};
  const RawTopic raw{&kDesc<VehicleAttitude>, &lock, words};
  lock.write_end(lock.write_begin());   // generation 1
  const uint32_t begun = lock.write_begin();   // publish 2 under way
  std::byte out[sizeof(VehicleAttitude)];
  EXPECT_EQ(raw.read(out), 0u);
  lock.write_end(begun);
  EXPECT_EQ(raw.read(out), 2u);
}

// Real concurrency on the host: every copy a reader gets is one whole message.
TEST(Topic, ConcurrentReaderNeverSeesATornMessage) {
  Topic<SensorMag, Context::kIsr> t;
  constexpr uint32_t kWholeCopiesWanted = 20'000;
  constexpr uint32_t kMaxPublishes = 20'000'000;   // bound if the reader is starved
  std::atomic<bool> reader_ready{false}, done{false};
  std::atomic<uint32_t> whole{0};
  uint32_t published = 0;
  std::thread writer([&] {
    while (!reader_ready.load()) std::this_thread::yield();
    for (uint32_t i = 1; i <= kMaxPublishes && whole.load(std::memory_order_relaxed) < kWholeCopiesWanted; ++i) {
      const float v = static_cast<float>(i);
      t.publish(SensorMag{i, v, v, v});
      published = i;
    }
    done = true;
  });
  Subscription<SensorMag, Context::kIsr> sub(t);
  uint64_t torn = 0, last = 0, mixed = 0, backwards = 0;
  SensorMag m{};
  reader_ready = true;
  while (!done.load()) {
    if (!sub.updated()) continue;
    if (!sub.update(&m)) {
      ++torn;
      continue;
    }
    const float v = static_cast<float>(m.timestamp);
    if (m.x != v || m.y != v || m.z != v) ++mixed;
    if (m.timestamp < last) ++backwards;   // never older than a copy before it
    last = m.timestamp;
    whole.fetch_add(1, std::memory_order_relaxed);
  }
  writer.join();
  EXPECT_EQ(mixed, 0u) << "copies mixing two messages";
  EXPECT_EQ(backwards, 0u);
  ASSERT_TRUE(sub.copy(&m));
  EXPECT_EQ(m.timestamp, published);
  EXPECT_GT(whole.load(), 0u);
  RecordProperty("torn_copies_given_up", static_cast<int>(torn));
}

TEST(Registry, EveryTopicIsDescribedByItsUlogName) {
  std::set<std::string> names;
  for (const canopy::StructDesc* d : Hub::kDescs) {
    ASSERT_NE(d, nullptr);
    EXPECT_TRUE(well_formed(*d)) << d->name;
    EXPECT_STREQ(d->fields[0].name, "timestamp");
    EXPECT_TRUE(names.insert(d->name).second) << "duplicate " << d->name;
    for (const char* p = d->name; *p != '\0'; ++p) {
      EXPECT_TRUE((*p >= 'a' && *p <= 'z') || (*p >= '0' && *p <= '9') || *p == '_') << d->name;
    }
  }
  EXPECT_EQ(names.size(), Hub::kCount);
  EXPECT_TRUE(names.count("vehicle_attitude"));
  EXPECT_TRUE(names.count("actuator_motors"));
}

TEST(Registry, FieldTableMatchesTheStruct) {
  const canopy::StructDesc& d = kDesc<VehicleLocalPosition>;
  EXPECT_STREQ(d.name, "vehicle_local_position");
  EXPECT_EQ(d.size, sizeof(VehicleLocalPosition));
  ASSERT_EQ(d.field_count, 10u);
  EXPECT_STREQ(d.fields[7].name, "dist_bottom");
  EXPECT_EQ(d.fields[7].offset, offsetof(VehicleLocalPosition, dist_bottom));
  EXPECT_EQ(d.fields[7].type, canopy::FieldType::kFloat);
  EXPECT_EQ(d.fields[9].type, canopy::FieldType::kBool);
  EXPECT_EQ(packed_size(d), 38u);
  const canopy::StructDesc& a = kDesc<ActuatorMotors>;
  EXPECT_STREQ(a.fields[1].name, "control");
  EXPECT_EQ(a.fields[1].array_len, kMaxMotors);
}

TEST(Registry, WellFormedRejectsAGapOrAMissingTimestamp) {
  const canopy::FieldDesc gap[] = {{"timestamp", canopy::FieldType::kUint64, 1, 0},
                                   {"x", canopy::FieldType::kFloat, 1, 12}};
  EXPECT_FALSE(well_formed({"gap", gap, 2, 16}));
  const canopy::FieldDesc no_ts[] = {{"time", canopy::FieldType::kUint64, 1, 0}};
  EXPECT_FALSE(well_formed({"no_ts", no_ts, 1, 8}));
  const canopy::FieldDesc too_long[] = {{"timestamp", canopy::FieldType::kUint64, 1, 0},
                                        {"x", canopy::FieldType::kFloat, 4, 8}};
  EXPECT_FALSE(well_formed({"too_long", too_long, 2, 16}));
  EXPECT_TRUE(well_formed({"ok", too_long, 2, 24}));
}

TEST(Hub, RawViewReadsTheSameBytesAsTheTypedTopic) {
  Hub hub;
  VehicleStatus s{};
  s.timestamp = 77;
  s.arming_state = 2;
  s.nav_state = 4;
  hub.publish(s);
  const std::size_t i = Hub::index_of("vehicle_status");
  ASSERT_LT(i, Hub::kCount);
  EXPECT_EQ(Hub::index_of("no_such_topic"), Hub::kCount);
  const RawTopic raw = hub.raw(i);
  EXPECT_EQ(raw.desc, &kDesc<VehicleStatus>);
  EXPECT_EQ(raw.generation(), 1u);
  alignas(8) std::byte buf[sizeof(VehicleStatus)];
  ASSERT_EQ(raw.read(buf), 1u);
  VehicleStatus back{};
  std::memcpy(&back, buf, sizeof(back));
  EXPECT_EQ(back.timestamp, 77u);
  EXPECT_EQ(back.nav_state, 4);
  // Other topics are untouched.
  for (std::size_t k = 0; k < Hub::kCount; ++k) {
    if (k != i) {
      EXPECT_EQ(hub.raw(k).generation(), 0u) << Hub::kDescs[k]->name;
    }
  }
  auto sub = hub.subscribe<VehicleStatus>();
  EXPECT_TRUE(sub.updated());
}
}  // namespace
