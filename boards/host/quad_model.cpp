// QuadModel: the host board's tiny rigid-body plant. Explicit Euler on a rigid body with four
// lagged rotors; flat ground at z = 0. Good enough to close the loop in unit tests.
#include <cmath>

#include "boards/host/host.hpp"

namespace canopy::boards::host {
namespace {

// Motor geometry matching the mixer signs of DESIGN §4 (paper Algorithm 1):
//   PWM1 = T - yaw + roll + pitch   PWM2 = T + yaw - roll + pitch
//   PWM3 = T - yaw - roll - pitch   PWM4 = T + yaw + roll - pitch
// A positive roll command (right wing down, +X torque) raises motors on the left (y < 0); a
// positive pitch command (nose up, +Y torque) raises the front ones (x > 0); a positive yaw
// command (+Z, clockwise from above) raises the motors whose reaction torque is +Z, i.e. the
// props spinning counter-clockwise seen from above.
struct MotorGeometry {
  float x;      // forward, in units of arm / sqrt(2)
  float y;      // right
  float spin;   // +1: prop turns clockwise seen from above (reaction torque -Z)
};
constexpr std::array<MotorGeometry, 4> kMotors{{
    {+1.0f, -1.0f, +1.0f},  // 1 front-left,  CW
    {+1.0f, +1.0f, -1.0f},  // 2 front-right, CCW
    {-1.0f, +1.0f, +1.0f},  // 3 rear-right,  CW
    {-1.0f, -1.0f, -1.0f},  // 4 rear-left,   CCW
}};
constexpr float kInvSqrt2 = 0.70710678f;
constexpr float kRangeMountHeightM = 0.05f;   // sensor height above the ground when landed
constexpr float kRangeMaxM = 12.0f;
constexpr std::array<float, 3> kEarthFieldNedGauss{0.21f, 0.0f, 0.42f};

using V3 = std::array<float, 3>;

V3 rotate(const std::array<float, 4>& q, const V3& v) {  // body -> world
  const float w = q[0], x = q[1], y = q[2], z = q[3];
  const float r00 = 1 - 2 * (y * y + z * z), r01 = 2 * (x * y - w * z), r02 = 2 * (x * z + w * y);
  const float r10 = 2 * (x * y + w * z), r11 = 1 - 2 * (x * x + z * z), r12 = 2 * (y * z - w * x);
  const float r20 = 2 * (x * z - w * y), r21 = 2 * (y * z + w * x), r22 = 1 - 2 * (x * x + y * y);
  return {r00 * v[0] + r01 * v[1] + r02 * v[2], r10 * v[0] + r11 * v[1] + r12 * v[2],
          r20 * v[0] + r21 * v[1] + r22 * v[2]};
}
V3 rotate_inv(const std::array<float, 4>& q, const V3& v) {  // world -> body
  return rotate({q[0], -q[1], -q[2], -q[3]}, v);
}

}  // namespace

QuadModel::QuadModel(const QuadParams& p) : p_(p) { reset(); }

void QuadModel::reset(const QuadState& s) {
  s_ = s;
  last_accel_body_ = rotate_inv(s_.q_wxyz, {0.0f, 0.0f, -p_.gravity_m_s2});
}

float QuadModel::hover_output() const { return p_.mass_kg * p_.gravity_m_s2 / (4.0f * p_.max_thrust_n); }

void QuadModel::step(const hal::MotorCommand& cmd, float dt_s) {
  // Rotor lag.
  float total = 0.0f;
  V3 torque{0.0f, 0.0f, 0.0f};
  const float alpha = dt_s / (p_.motor_tau_s + dt_s);
  const float r = p_.arm_m * kInvSqrt2;
  for (std::size_t i = 0; i < 4; ++i) {
    float u = (cmd.armed && i < cmd.count) ? cmd.output[i] : 0.0f;
    if (!std::isfinite(u)) u = 0.0f;
    u = u < 0.0f ? 0.0f : (u > 1.0f ? 1.0f : u);
    s_.thrust_n[i] += alpha * (u * p_.max_thrust_n - s_.thrust_n[i]);
    const float t = s_.thrust_n[i];
    total += t;
    torque[0] += -kMotors[i].y * r * t;
    torque[1] += kMotors[i].x * r * t;
    torque[2] += -kMotors[i].spin * p_.yaw_torque_per_n * t;
  }

  // Translational: thrust along body -Z, gravity, linear drag.
  const V3 f_world = rotate(s_.q_wxyz, {0.0f, 0.0f, -total});
  V3 acc{};
  for (int k = 0; k < 3; ++k) {
    acc[k] = f_world[k] / p_.mass_kg - p_.drag_n_per_m_s * s_.vel_ned_m_s[k] / p_.mass_kg;
  }
  acc[2] += p_.gravity_m_s2;

  // Rotational: Euler's equations with diagonal inertia.
  V3& w = s_.rate_frd_rad_s;
  const auto& I = p_.inertia_kg_m2;
  const V3 wdot{(torque[0] - (I[2] - I[1]) * w[1] * w[2]) / I[0],
                (torque[1] - (I[0] - I[2]) * w[2] * w[0]) / I[1],
                (torque[2] - (I[1] - I[0]) * w[0] * w[1]) / I[2]};

  const bool pushing_down = acc[2] >= 0.0f;
  if (s_.on_ground && pushing_down) {
    // Resting on the ground: no motion; the accelerometer reads the ground reaction.
    s_.vel_ned_m_s = {0.0f, 0.0f, 0.0f};
    w = {0.0f, 0.0f, 0.0f};
    s_.pos_ned_m[2] = 0.0f;
    last_accel_body_ = rotate_inv(s_.q_wxyz, {0.0f, 0.0f, -p_.gravity_m_s2});
    return;
  }
  s_.on_ground = false;
  for (int k = 0; k < 3; ++k) {
    s_.vel_ned_m_s[k] += acc[k] * dt_s;
    s_.pos_ned_m[k] += s_.vel_ned_m_s[k] * dt_s;
    w[k] += wdot[k] * dt_s;
  }
  // Specific force = acceleration minus gravity, in body.
  last_accel_body_ = rotate_inv(s_.q_wxyz, {acc[0], acc[1], acc[2] - p_.gravity_m_s2});

  // q += 0.5 q (x) (0, w) dt, renormalised.
  auto& q = s_.q_wxyz;
  const float hw = 0.5f * dt_s;
  const std::array<float, 4> dq{-q[1] * w[0] - q[2] * w[1] - q[3] * w[2],
                                q[0] * w[0] + q[2] * w[2] - q[3] * w[1],
                                q[0] * w[1] - q[1] * w[2] + q[3] * w[0],
                                q[0] * w[2] + q[1] * w[1] - q[2] * w[0]};
  float n = 0.0f;
  for (int k = 0; k < 4; ++k) {
    q[k] += hw * dq[k];
    n += q[k] * q[k];
  }
  n = 1.0f / std::sqrt(n);
  for (float& c : q) c *= n;

  if (s_.pos_ned_m[2] >= 0.0f) {
    // Touchdown: stop, keep heading, settle level (the legs take the tilt out).
    s_.pos_ned_m[2] = 0.0f;
    s_.vel_ned_m_s = {0.0f, 0.0f, 0.0f};
    w = {0.0f, 0.0f, 0.0f};
    const float yaw = std::atan2(2.0f * (q[0] * q[3] + q[1] * q[2]),
                                 1.0f - 2.0f * (q[2] * q[2] + q[3] * q[3]));
    q = {std::cos(0.5f * yaw), 0.0f, 0.0f, std::sin(0.5f * yaw)};
    s_.on_ground = true;
    last_accel_body_ = rotate_inv(q, {0.0f, 0.0f, -p_.gravity_m_s2});
  }
}

float QuadModel::noise(float half_width) const {
  // xorshift32: deterministic, cheap, good enough to make every sample differ.
  noise_state_ ^= noise_state_ << 13;
  noise_state_ ^= noise_state_ >> 17;
  noise_state_ ^= noise_state_ << 5;
  constexpr float kInv2Pow32 = 1.0f / 4294967296.0f;
  return half_width * (2.0f * static_cast<float>(noise_state_) * kInv2Pow32 - 1.0f);
}

void QuadModel::imu(hal::ImuSample& out) const {
  out.gyro_rad_s = s_.rate_frd_rad_s;
  out.accel_m_s2 = last_accel_body_;
  for (std::size_t i = 0; i < 3; ++i) {
    out.gyro_rad_s[i] += noise(kGyroNoiseRadS);
    out.accel_m_s2[i] += noise(kAccelNoiseMS2);
  }
  out.integration_interval_s = 0.0f;
}

void QuadModel::range(hal::RangeSample& out) const {
  const V3 down_body_in_world = rotate(s_.q_wxyz, {0.0f, 0.0f, 1.0f});
  const float cos_tilt = down_body_in_world[2];
  const float h = altitude_m() + kRangeMountHeightM;
  if (cos_tilt < 0.5f) {
    out.range_m = kRangeMaxM;
    out.valid = false;
    return;
  }
  out.range_m = h / cos_tilt + noise(kRangeNoiseM);
  out.valid = out.range_m <= kRangeMaxM;
}

void QuadModel::flow(float interval_s, hal::FlowSample& out) const {
  hal::RangeSample r;
  range(r);
  const V3 v_body = rotate_inv(s_.q_wxyz, s_.vel_ned_m_s);
  const float d = r.range_m > 0.01f ? r.range_m : 0.01f;
  out.integration_interval_s = interval_s;
  out.gyro_integral_rad = {s_.rate_frd_rad_s[0] * interval_s, s_.rate_frd_rad_s[1] * interval_s};
  out.flow_integral_rad = {out.gyro_integral_rad[0] + v_body[1] / d * interval_s,
                           out.gyro_integral_rad[1] - v_body[0] / d * interval_s};
  out.quality = r.valid ? 255 : 0;
}

void QuadModel::mag(hal::MagSample& out) const { out.field_gauss = rotate_inv(s_.q_wxyz, kEarthFieldNedGauss); }

float QuadModel::tilt_deg() const {
  const V3 d = rotate(s_.q_wxyz, {0.0f, 0.0f, 1.0f});
  const float c = d[2] > 1.0f ? 1.0f : (d[2] < -1.0f ? -1.0f : d[2]);
  return std::acos(c) * 57.29578f;
}

float QuadModel::roll_deg() const {
  const auto& q = s_.q_wxyz;
  return std::atan2(2.0f * (q[0] * q[1] + q[2] * q[3]), 1.0f - 2.0f * (q[1] * q[1] + q[2] * q[2])) *
         57.29578f;
}

float QuadModel::pitch_deg() const {
  const auto& q = s_.q_wxyz;
  float s = 2.0f * (q[0] * q[2] - q[3] * q[1]);
  s = s > 1.0f ? 1.0f : (s < -1.0f ? -1.0f : s);
  return std::asin(s) * 57.29578f;
}

}  // namespace canopy::boards::host
