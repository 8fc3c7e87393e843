#include "firmware/stages/estimator/estimator.hpp"

#include <cmath>

#include "firmware/stages/convert/convert.hpp"

namespace canopy::stages {

namespace {
constexpr float kEarthG = 9.80665f;
}

void Estimator::configure(const EstimatorParams& p) {
  estimation::AttitudeEstimatorConfig ec = ahrs_.config();
  ec.kp = p.ahrs_kp;
  ec.mag_kp = ec.kp;
  ec.ki = p.ahrs_ki;
  ahrs_.set_config(ec);
  acc_comp_enabled_ = p.ahrs_acc_comp;
}

bool Estimator::update_imu(const topics::SensorCombined& s, bool armed) {
  const math::Vec3<float> gyro = vec3_of(s.gyro_rad);
  accel_ = vec3_of(s.accelerometer_m_s2);
  const uint32_t dt = s.gyro_integral_dt;
  if (dt == 0) return false;   // first sample: nothing to integrate yet
  if (acc_comp_enabled_ && acc_comp_ned_.squaredNorm() > 0.0f) {
    // Specific force minus the vehicle's own horizontal acceleration (rotated into body).
    const math::Vec3<float> a_body = ahrs_.attitude().conjugate() * acc_comp_ned_;
    ahrs_.update(gyro, accel_ - a_body, dt);
  } else {
    ahrs_.update(gyro, accel_, dt);
  }
  if (!armed && ahrs_.initialised()) check_rest_attitude();
  pos_.predict(s.timestamp, ahrs_.attitude(), accel_);
  return true;
}

// Disarmed only: if the accelerometer (at rest, |a| ~ g) keeps disagreeing with the estimated
// tilt, restart the estimator so it re-initialises from the accelerometer.
void Estimator::check_rest_attitude() {
  const float a2 = accel_.squaredNorm();
  const float g2 = kEarthG * kEarthG;
  if (a2 < kRestAccelMinG * kRestAccelMinG * g2 || a2 > kRestAccelMaxG * kRestAccelMaxG * g2) {
    tilt_disagree_ = 0;
    return;
  }
  const math::Quat<float>& q = ahrs_.attitude();
  const math::Vec3<float> down_b(2.0f * (q.x() * q.z() - q.w() * q.y()),
                                 2.0f * (q.y() * q.z() + q.w() * q.x()),
                                 q.w() * q.w() - q.x() * q.x() - q.y() * q.y() + q.z() * q.z());
  const float c = (-accel_).dot(down_b) / std::sqrt(a2);
  if (c >= kReinitTiltErrorCos) {
    tilt_disagree_ = 0;
    return;
  }
  if (++tilt_disagree_ >= kReinitSamples) {
    ahrs_.reset();
    pos_.reset();
    tilt_disagree_ = 0;
    restarts_.bump();
  }
}

void Estimator::update_mag(const hal::MagSample& m) {
  ahrs_.set_mag(math::Vec3<float>(m.field_gauss[0], m.field_gauss[1], m.field_gauss[2]));
}

bool Estimator::update_range(const hal::RangeSample& r, uint64_t now_us) {
  const bool accepted = pos_.update_range(r);
  if (r.valid && std::isfinite(r.range_m)) {
    const float h = r.range_m * math::constrain(cos_tilt_of(ahrs_.attitude()), 0.0f, 1.0f);
    if (have_range_ && now_us > range_last_us_) {
      const float rdt = static_cast<float>(now_us - range_last_us_) * 1e-6f;
      range_climb_m_s_ += kRangeClimbFilter * ((h - range_height_m_) / rdt - range_climb_m_s_);
    }
    range_height_m_ = h;
    range_last_us_ = now_us;
    have_range_ = true;
  }
  return accepted;
}

bool Estimator::update_flow(const hal::FlowSample& f) { return pos_.update_flow(f); }

// Horizontal acceleration from the (flow-aided) velocity estimate, low-passed and bounded.
// Zero on the ground or without a valid horizontal estimate.
void Estimator::update_slow(float dt, bool flying) {
  const estimation::PositionEstimate& pe = pos_.estimate();
  if (!acc_comp_enabled_ || !flying || !pe.xy_valid || dt <= 0.0f) {
    acc_comp_ned_ = math::Vec3<float>::Zero();
    have_prev_vel_ = false;
    return;
  }
  const math::Vec3<float> v(pe.velocity_ned_m_s.x(), pe.velocity_ned_m_s.y(), 0.0f);
  if (have_prev_vel_) {
    const math::Vec3<float> a = (v - prev_vel_ned_) / dt;
    acc_comp_ned_ += kAccCompFilter * (a - acc_comp_ned_);
    for (int i = 0; i < 2; ++i) {
      acc_comp_ned_[i] = math::constrain(acc_comp_ned_[i], -kAccCompMaxMs2, kAccCompMaxMs2);
    }
    acc_comp_ned_.z() = 0.0f;
  }
  prev_vel_ned_ = v;
  have_prev_vel_ = true;
}

void Estimator::attitude(uint64_t now_us, topics::VehicleAttitude& out) const {
  out.timestamp = now_us;
  store(ahrs_.attitude(), out.q);
  out.initialised = ahrs_.initialised();
  out.valid = ahrs_.initialised() && !ahrs_.fast_convergence_active();
}

void Estimator::angular_velocity(uint64_t now_us, topics::VehicleAngularVelocity& out) const {
  out.timestamp = now_us;
  const math::Vec3<float>& r = ahrs_.rates();
  for (int i = 0; i < 3; ++i) out.xyz[i] = r[i];
}

void Estimator::local_position(uint64_t now_us, topics::VehicleLocalPosition& out) const {
  const estimation::PositionEstimate& pe = pos_.estimate();
  out.timestamp = pe.timestamp_us != 0 ? pe.timestamp_us : now_us;
  out.x = pe.position_ned_m.x();
  out.y = pe.position_ned_m.y();
  out.z = pe.position_ned_m.z();
  out.vx = pe.velocity_ned_m_s.x();
  out.vy = pe.velocity_ned_m_s.y();
  out.vz = pe.velocity_ned_m_s.z();
  out.dist_bottom = pe.height_agl_m;
  out.xy_valid = pe.xy_valid;
  out.z_valid = pe.z_valid;
}

topics::RangeHeight Estimator::range_height() const {
  topics::RangeHeight r{};
  r.timestamp = range_last_us_;
  r.height = range_height_m_;
  r.climb_rate = range_climb_m_s_;
  return r;
}

}  // namespace canopy::stages
