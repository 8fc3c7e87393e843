// Float vs Fixed (Q16.16) on one recorded synthetic flight: estimator, attitude controller,
// rate PID (with its filters) and mixer instantiated with both scalars and fed the same data.
// Stated tolerances (also in control.hpp), measured values in brackets:
//   stage by stage (each Fixed stage gets the float pipeline's inputs, so errors do not compound):
//     attitude estimate  <= 0.02 deg (0.0026)   attitude-controller rates <= 5e-3 rad/s (1.1e-3)
//     rate-ctrl torque   <= 5e-4 (1.0e-4)       mixer outputs             <= 5e-4 (5.8e-5)
//   end to end (Fixed chain fed only by the sensors): attitude <= 0.02 deg, mixer <= 5e-3
//   (4.8e-4).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <vector>

#include "firmware/control/control.hpp"
#include "firmware/estimation/estimation.hpp"
#include "tests/unit/estimation/synthetic_flight.hpp"

namespace cc = canopy::control;
namespace ce = canopy::estimation;
namespace cm = canopy::math;
using canopy::testing::SyntheticImu;
using canopy::testing::SyntheticImuConfig;
using canopy::testing::Vec3d;
using cm::Fixed;

namespace {

struct Record {
  canopy::testing::ImuTruthSample imu;
  cm::Quat<double> sp;
  double thrust;
  bool mag;
};

// 10 s at 1 kHz: rotation up to ~1 rad/s, gyro bias, noise; a wandering attitude setpoint.
std::vector<Record> record_flight_once() {
  SyntheticImuConfig c;
  c.rate_amplitude = Vec3d(1.0, 0.8, 0.6);
  c.gyro_bias = Vec3d(0.01, -0.02, 0.005);
  c.gyro_noise = 0.004;
  c.accel_noise = 0.08;
  c.mag_noise = 0.002;
  c.seed = 2024;
  SyntheticImu imu(c);
  std::vector<Record> r;
  r.reserve(10000);
  for (int i = 0; i < 10000; ++i) {
    const double t = i * 1e-3;
    Record rec;
    rec.imu = imu.step();
    rec.sp = cm::quat_from_euler(0.3 * std::sin(0.7 * t), 0.25 * std::sin(0.5 * t + 1.0),
                                 0.8 * std::sin(0.2 * t));
    rec.thrust = 0.6 + 0.2 * std::sin(1.3 * t);
    rec.mag = (i % 10) == 0;
    r.push_back(rec);
  }
  return r;
}

const std::vector<Record>& recorded_flight() {
  static const std::vector<Record> flight = record_flight_once();
  return flight;
}

template <class T>
struct Chain {
  ce::AttitudeEstimator<T> est;
  cc::AttitudeController<T> att;
  cc::RateController<T> rate;
  cc::Mixer<T> mix;
  Chain() { est.reset(); }
};

double max_abs_diff(const float* a, const Fixed* b) {
  double m = 0.0;
  for (int i = 0; i < cc::kMotorCount; ++i) {
    m = std::max(m, std::fabs(static_cast<double>(a[i]) - static_cast<double>(b[i])));
  }
  return m;
}

}  // namespace

TEST(FloatVsFixed, StageByStageAgreementOnRecordedFlight) {
  const auto& flight = recorded_flight();
  Chain<float> f;
  Chain<Fixed> x;
  double att_err = 0, rate_sp_err = 0, torque_err = 0, mix_err = 0;
  for (size_t i = 0; i < flight.size(); ++i) {
    const Record& r = flight[i];
    const auto gyro_f = cm::cast_vec<float>(r.imu.gyro);
    const auto accel_f = cm::cast_vec<float>(r.imu.accel);
    if (r.mag) {
      f.est.set_mag(cm::cast_vec<float>(r.imu.mag));
      x.est.set_mag(cm::cast_vec<Fixed>(r.imu.mag));
    }
    ASSERT_TRUE(f.est.update(gyro_f, accel_f, r.imu.dt_us));
    ASSERT_TRUE(x.est.update(cm::cast_vec<Fixed>(gyro_f), cm::cast_vec<Fixed>(accel_f), r.imu.dt_us));
    // Attitude controller: both get the float estimate.
    const auto sp_f = r.sp.cast<float>();
    const auto rsp_f = f.att.update(f.est.attitude(), sp_f);
    const auto rsp_x = x.att.update(cm::cast_quat<Fixed>(f.est.attitude()), cm::cast_quat<Fixed>(sp_f));
    // Rate controller: both get the float setpoint and float rates.
    const auto rates_f = f.est.rates();
    const auto tq_f = f.rate.update(rsp_f, rates_f, r.imu.dt_us);
    const auto tq_x = x.rate.update(cm::cast_vec<Fixed>(rsp_f), cm::cast_vec<Fixed>(rates_f), r.imu.dt_us);
    // Mixer: both get the float torque.
    const float* m_f = f.mix.mix(static_cast<float>(r.thrust), tq_f);
    const Fixed* m_x = x.mix.mix(Fixed(r.thrust), cm::cast_vec<Fixed>(tq_f));
    f.rate.set_saturated(f.mix.saturated());
    x.rate.set_saturated(f.mix.saturated());
    if (i < 100) continue;  // both initialise on the first sample; skip the first 0.1 s
    att_err = std::max(att_err, cm::angle_between(f.est.attitude(), x.est.attitude()));
    rate_sp_err = std::max(rate_sp_err, (rsp_f.cast<double>() - cm::cast_vec<double>(rsp_x)).cwiseAbs().maxCoeff());
    torque_err = std::max(torque_err, (tq_f.cast<double>() - cm::cast_vec<double>(tq_x)).cwiseAbs().maxCoeff());
    mix_err = std::max(mix_err, max_abs_diff(m_f, m_x));
  }
  std::printf("stage max diffs: attitude %.4f deg, rate sp %.2e rad/s, torque %.2e, mixer %.2e\n",
              canopy::testing::deg(att_err), rate_sp_err, torque_err, mix_err);
  EXPECT_LT(canopy::testing::deg(att_err), 0.02);
  EXPECT_LT(rate_sp_err, 5e-3);
  EXPECT_LT(torque_err, 5e-4);
  EXPECT_LT(mix_err, 5e-4);
}

TEST(FloatVsFixed, EndToEndAgreementOnRecordedFlight) {
  const auto& flight = recorded_flight();
  Chain<float> f;
  Chain<Fixed> x;
  double mix_err = 0, att_err = 0;
  for (size_t i = 0; i < flight.size(); ++i) {
    const Record& r = flight[i];
    if (r.mag) {
      f.est.set_mag(cm::cast_vec<float>(r.imu.mag));
      x.est.set_mag(cm::cast_vec<Fixed>(r.imu.mag));
    }
    const auto gyro_f = cm::cast_vec<float>(r.imu.gyro);
    const auto accel_f = cm::cast_vec<float>(r.imu.accel);
    f.est.update(gyro_f, accel_f, r.imu.dt_us);
    x.est.update(cm::cast_vec<Fixed>(gyro_f), cm::cast_vec<Fixed>(accel_f), r.imu.dt_us);
    const auto tq_f = f.rate.update(f.att.update(f.est.attitude(), r.sp.cast<float>()), f.est.rates(), r.imu.dt_us);
    const auto tq_x = x.rate.update(x.att.update(x.est.attitude(), cm::cast_quat<Fixed>(r.sp)), x.est.rates(), r.imu.dt_us);
    const float* m_f = f.mix.mix(static_cast<float>(r.thrust), tq_f);
    const Fixed* m_x = x.mix.mix(Fixed(r.thrust), tq_x);
    f.rate.set_saturated(f.mix.saturated());
    x.rate.set_saturated(x.mix.saturated());
    if (i < 100) continue;
    att_err = std::max(att_err, cm::angle_between(f.est.attitude(), x.est.attitude()));
    mix_err = std::max(mix_err, max_abs_diff(m_f, m_x));
  }
  std::printf("end-to-end max diffs: attitude %.4f deg, mixer %.2e\n", canopy::testing::deg(att_err), mix_err);
  EXPECT_LT(canopy::testing::deg(att_err), 0.02);
  EXPECT_LT(mix_err, 5e-3);
}
