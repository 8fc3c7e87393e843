// boards/sitl: SlotCamera, canopy-fw's camera, in the lockstep: a step sees only the frames the
// simulator published by its sample time; the slot is opened when a step first asks for it; a
// frame of another size than the model's input is refused and remembered.
#include <gtest/gtest.h>
#include <unistd.h>

#include <string>
#include <vector>

#include "boards/sitl/sitl.hpp"

namespace canopy::boards::sitl {
namespace {

std::string unique_name(const char* tag) { return std::string("fwcam-") + tag + "-" + std::to_string(::getpid()); }

std::vector<uint8_t> frame(uint32_t w, uint32_t h, uint8_t v) { return std::vector<uint8_t>(w * h * 3, v); }

TEST(SitlSlotCamera, AStepSeesOnlyFramesPublishedByItsSampleTime) {
  const std::string name = unique_name("step");
  camera_link::FrameWriter w;
  ASSERT_EQ(w.open(name.c_str(), 4, 4), camera_link::LinkError::kNone);
  SlotCamera cam;
  cam.configure(name, 4, 4);
  camera_link::LinkError why{};
  ASSERT_TRUE(cam.try_open(why));
  ASSERT_EQ(w.write(49'000, 50'000, 4, 4, frame(4, 4, 1)), camera_link::LinkError::kNone);
  // The simulator is a step ahead: it already wrote the frame of t = 100 ms.
  ASSERT_EQ(w.write(99'000, 100'000, 4, 4, frame(4, 4, 2)), camera_link::LinkError::kNone);
  hal::CameraFrame f;
  cam.begin_step(49'000);
  EXPECT_EQ(cam.grab(f), hal::ReadStatus::kNoData);
  cam.begin_step(99'000);
  ASSERT_EQ(cam.grab(f), hal::ReadStatus::kNew);
  EXPECT_EQ(f.timestamp_us, 49'000u);
  EXPECT_EQ(f.bgr[0], 1);
  EXPECT_EQ(cam.grab(f), hal::ReadStatus::kNoData);   // the same step asks again: nothing new
  cam.begin_step(100'000);
  ASSERT_EQ(cam.grab(f), hal::ReadStatus::kNew);
  EXPECT_EQ(f.bgr[0], 2);
  w.unlink();
}

TEST(SitlSlotCamera, TheSlotIsOpenedWhenAStepFirstAsksForIt) {
  const std::string name = unique_name("late");
  SlotCamera cam;
  cam.configure(name, 4, 4);
  hal::CameraFrame f;
  cam.begin_step(1'000);
  EXPECT_EQ(cam.grab(f), hal::ReadStatus::kNoData);   // no slot yet
  EXPECT_FALSE(cam.is_open());
  camera_link::FrameWriter w;
  ASSERT_EQ(w.open(name.c_str(), 4, 4), camera_link::LinkError::kNone);
  ASSERT_EQ(w.write(0, 1'000, 4, 4, frame(4, 4, 9)), camera_link::LinkError::kNone);
  ASSERT_EQ(cam.grab(f), hal::ReadStatus::kNew);   // no board retry loop in between
  EXPECT_TRUE(cam.is_open());
  EXPECT_EQ(f.bgr[0], 9);
  w.unlink();
}

TEST(SitlSlotCamera, AFrameOfAnotherSizeThanTheModelInputIsRefused) {
  const std::string name = unique_name("size");
  camera_link::FrameWriter w;
  ASSERT_EQ(w.open(name.c_str(), 8, 8), camera_link::LinkError::kNone);
  SlotCamera cam;
  cam.configure(name, 4, 4);
  ASSERT_EQ(w.write(0, 1'000, 8, 6, frame(8, 6, 3)), camera_link::LinkError::kNone);
  hal::CameraFrame f;
  cam.begin_step(1'000);
  EXPECT_EQ(cam.grab(f), hal::ReadStatus::kFault);
  EXPECT_TRUE(cam.size_mismatch());
  EXPECT_EQ(cam.bad_width(), 8u);
  EXPECT_EQ(cam.bad_height(), 6u);
  w.unlink();
}

}  // namespace
}  // namespace canopy::boards::sitl
