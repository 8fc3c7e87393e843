// Simbody model of the airframe and the lean fixed-step path (see airframe.hpp).
#include "sitl/airframe/airframe.hpp"

#include <Simbody.h>

#include <algorithm>
#include <cmath>


namespace canopy::sitl {
namespace {

constexpr int kFootCount = 4;
constexpr double kFootSpreadOfArm = 0.6;  // feet sit under the arms at 60 % of the arm length
constexpr int kFreeQ = 7;                 // quaternion (w, x, y, z) then position, in Ground
constexpr int kFreeU = 6;                 // angular velocity then linear velocity, in Ground
constexpr double kSlopeStepM = 0.05;      // central-difference step for the terrain's slope

Eigen::Vector3d to_eigen(const SimTK::Vec3& v) { return {v[0], v[1], v[2]}; }
SimTK::Vec3 to_simtk(const Eigen::Vector3d& v) { return {v.x(), v.y(), v.z()}; }

}  // namespace

RotorConstants rotor_constants(const AirframeConfig& c) {
  constexpr double kPi = 3.14159265358979323846;
  RotorConstants r;
  const double d4 = std::pow(c.prop_diameter_m, 4);
  const double d5 = d4 * c.prop_diameter_m;
  // n = w / 2pi: T = C_T rho D^4 w^2 / (4 pi^2); Q = P / w = C_P rho D^5 w^2 / (8 pi^3).
  r.k_thrust = c.thrust_coefficient * c.air_density_kg_m3 * d4 / (4.0 * kPi * kPi);
  r.k_torque = c.power_coefficient * c.air_density_kg_m3 * d5 / (8.0 * kPi * kPi * kPi);
  r.omega_max = c.max_rpm * 2.0 * kPi / 60.0;
  r.thrust_max = r.k_thrust * r.omega_max * r.omega_max;
  return r;
}

Eigen::Vector3d rotor_position(const AirframeConfig& c, int rotor) {
  const double a = c.arm_m / 1.41421356237309504880;
  switch (rotor) {
    case 0: return {a, -a, 0.0};   // front-left
    case 1: return {a, a, 0.0};    // front-right
    case 2: return {-a, a, 0.0};   // rear-right
    default: return {-a, -a, 0.0}; // rear-left
  }
}

int rotor_spin_sign(int rotor) { return (rotor % 2 == 0) ? 1 : -1; }

// Everything the custom force reads; updated in place by Airframe between steps.
struct ForceInputs {
  std::array<double, kRotorCount> thrust{};
  std::array<double, kRotorCount> reaction{};   // signed yaw torque on the body, N m
  std::array<Eigen::Vector3d, kRotorCount> rotor_pos{};
  std::array<Eigen::Vector3d, kFootCount> foot_pos{};
  Eigen::Vector3d wind{0, 0, 0};
  const AirframeConfig* config = nullptr;
  const GroundFunction* ground = nullptr;       // null: the plane D = 0
  // Outputs of the last force evaluation (for the state snapshot).
  mutable bool on_ground = false;
  mutable double contact_force = 0.0;
};

// Total external load except gravity (rotors, drag, ground) on the body, about its origin
// (the centre of mass), in Ground, from the pose and velocities in Ground. Shared by the
// Simbody force element and the lean step so both integrate the same model.
void compute_loads(const ForceInputs& in, const Eigen::Matrix3d& r, const Eigen::Vector3d& p,
                   const Eigen::Vector3d& v, const Eigen::Vector3d& w, Eigen::Vector3d& force,
                   Eigen::Vector3d& torque) {
  const AirframeConfig& c = *in.config;
  Eigen::Vector3d f_body(0, 0, 0);
  Eigen::Vector3d m_body(0, 0, 0);
  for (int i = 0; i < kRotorCount; ++i) {
    const Eigen::Vector3d f(0, 0, -in.thrust[i]);
    f_body += f;
    m_body += in.rotor_pos[i].cross(f);
    m_body.z() += in.reaction[i];
  }
  force = r * f_body;
  torque = r * m_body;

  // Aerodynamic drag on the air-relative velocity, and rotational damping.
  const Eigen::Vector3d v_air = v - in.wind;
  force -= (c.drag_linear_n_per_m_s + c.drag_quadratic_n_per_m2_s2 * v_air.norm()) * v_air;
  torque -= c.angular_drag_nm_per_rad_s * w;

  // Compliant ground (D = 0, or the terrain's D = h(n, e); below ground is z > h): spring-
  // damper feet along the surface normal with regularised Coulomb friction in the tangent plane.
  bool contact = false;
  double normal_total = 0.0;
  for (int i = 0; i < kFootCount; ++i) {
    const Eigen::Vector3d arm = r * in.foot_pos[i];
    const Eigen::Vector3d pf = p + arm;
    const Eigen::Vector3d vf = v + w.cross(arm);
    if (in.ground == nullptr) {
      const double depth = pf.z();
      if (depth <= 0.0) continue;
      const double normal = c.contact_stiffness_n_per_m * depth + c.contact_damping_n_s_per_m * vf.z();
      if (normal <= 0.0) continue;
      contact = true;
      normal_total += normal;
      Eigen::Vector3d ff(0, 0, -normal);
      const Eigen::Vector3d vt(vf.x(), vf.y(), 0.0);
      Eigen::Vector3d ft = -c.friction_damping_n_s_per_m * vt;
      const double limit = c.friction_coefficient * normal;
      const double ftn = ft.norm();
      if (ftn > limit) ft *= limit / ftn;
      ff += ft;
      force += ff;
      torque += arm.cross(ff);
      continue;
    }
    const GroundFunction& g = *in.ground;
    const double h = g(pf.x(), pf.y());
    const double below = pf.z() - h;
    if (below <= 0.0) continue;
    // Surface z = h(n, e): the unit normal pointing into the air is (h_n, h_e, -1) / |.|.
    const double dn = (g(pf.x() + kSlopeStepM, pf.y()) - g(pf.x() - kSlopeStepM, pf.y())) / (2.0 * kSlopeStepM);
    const double de = (g(pf.x(), pf.y() + kSlopeStepM) - g(pf.x(), pf.y() - kSlopeStepM)) / (2.0 * kSlopeStepM);
    Eigen::Vector3d up(dn, de, -1.0);
    const double len = up.norm();
    up /= len;
    const double depth = below / len;          // perpendicular penetration
    const double v_in = -vf.dot(up);           // speed into the ground
    const double normal = c.contact_stiffness_n_per_m * depth + c.contact_damping_n_s_per_m * v_in;
    if (normal <= 0.0) continue;
    contact = true;
    normal_total += normal;
    Eigen::Vector3d ff = normal * up;
    const Eigen::Vector3d vt = vf + v_in * up;  // tangential part of the foot velocity
    Eigen::Vector3d ft = -c.friction_damping_n_s_per_m * vt;
    const double limit = c.friction_coefficient * normal;
    const double ftn = ft.norm();
    if (ftn > limit) ft *= limit / ftn;
    ff += ft;
    force += ff;
    torque += arm.cross(ff);
  }
  in.on_ground = contact;
  in.contact_force = normal_total;
}

class AirframeForce : public SimTK::Force::Custom::Implementation {
 public:
  AirframeForce(const SimTK::MobilizedBody& body, const ForceInputs& in) : body_(body), in_(in) {}

  void calcForce(const SimTK::State& s, SimTK::Vector_<SimTK::SpatialVec>& body_forces,
                 SimTK::Vector_<SimTK::Vec3>&, SimTK::Vector&) const override {
    const SimTK::Rotation& r_gb = body_.getBodyRotation(s);
    Eigen::Matrix3d r;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) r(i, j) = r_gb[i][j];
    Eigen::Vector3d force, torque;
    compute_loads(in_, r, to_eigen(body_.getBodyOriginLocation(s)), to_eigen(body_.getBodyOriginVelocity(s)),
                  to_eigen(body_.getBodyAngularVelocity(s)), force, torque);
    body_forces[body_.getMobilizedBodyIndex()] += SimTK::SpatialVec(to_simtk(torque), to_simtk(force));
  }

  SimTK::Real calcPotentialEnergy(const SimTK::State&) const override { return 0.0; }

 private:
  const SimTK::MobilizedBody& body_;
  const ForceInputs& in_;
};

struct Airframe::Impl {
  SimTK::MultibodySystem system;
  SimTK::SimbodyMatterSubsystem matter{system};
  SimTK::GeneralForceSubsystem forces{system};
  SimTK::MobilizedBody::Free body;
  ForceInputs inputs;
  SimTK::State state;
  std::array<double, kFreeU> udot{};
  SimTK::Vector udot_v{kFreeU, 0.0};            // preallocated step buffers
  SimTK::Vector u_new{kFreeU, 0.0};
  SimTK::Vector qdot_v{kFreeQ, 0.0};
  SimTK::Vector_<SimTK::SpatialVec> a_gb;
  double omega_alpha = 1.0;   // per-step factor of the first-order motor lag
  Eigen::Matrix3d inertia_body = Eigen::Matrix3d::Identity();     // about the CoM, body frame
  Eigen::Matrix3d inertia_body_inv = Eigen::Matrix3d::Identity();
};

Airframe::Airframe(const AirframeConfig& config, uint64_t seed)
    : config_(config), rotor_(rotor_constants(config)), impl_(std::make_unique<Impl>()), rng_(seed) {
  validate(config_);
  Impl& m = *impl_;
  const AirframeConfig& c = config_;
  const double body_mass = c.mass_kg - kRotorCount * c.motor_mass_kg;
  const Eigen::Vector3d& b = c.body_box_m;
  SimTK::Inertia inertia(body_mass / 12.0 * (b.y() * b.y() + b.z() * b.z()),
                         body_mass / 12.0 * (b.x() * b.x() + b.z() * b.z()),
                         body_mass / 12.0 * (b.x() * b.x() + b.y() * b.y()));
  for (int i = 0; i < kRotorCount; ++i) {
    const Eigen::Vector3d pr = rotor_position(c, i);
    inertia += SimTK::Inertia::pointMassAt(to_simtk(pr), c.motor_mass_kg);
    m.inputs.rotor_pos[i] = pr;
    const Eigen::Vector3d foot(pr.x() * kFootSpreadOfArm, pr.y() * kFootSpreadOfArm, c.gear_height_m);
    m.inputs.foot_pos[i] = foot;
  }
  m.inputs.config = &config_;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) m.inertia_body(i, j) = inertia.toMat33()[i][j];
  m.inertia_body_inv = m.inertia_body.inverse();
  SimTK::Body::Rigid rigid(SimTK::MassProperties(c.mass_kg, SimTK::Vec3(0), inertia));
  m.body = SimTK::MobilizedBody::Free(m.matter.Ground(), SimTK::Transform(), rigid, SimTK::Transform());
  SimTK::Force::UniformGravity(m.forces, m.matter, SimTK::Vec3(0, 0, c.gravity_m_s2));
  SimTK::Force::Custom(m.forces, new AirframeForce(m.body, m.inputs));
  m.system.setUseUniformBackground(true);
  m.state = m.system.realizeTopology();
  m.a_gb.resize(m.matter.getNumBodies());
  m.omega_alpha = 1.0 - std::exp(-kStepS / c.motor_time_constant_s);
  reset(0.0, 0.0, 0.0);
}

Airframe::~Airframe() = default;

void Airframe::reset(double north_m, double east_m, double yaw_rad) {
  Impl& m = *impl_;
  m.state.setTime(0.0);
  const SimTK::Rotation rot(yaw_rad, SimTK::ZAxis);
  // Feet just touching: the settled compression is a millimetre, reached within a few steps.
  // On terrain the highest ground under a foot sets the height, so no foot starts below it.
  double ground = ground_d(north_m, east_m);
  for (const Eigen::Vector3d& f : m.inputs.foot_pos) {
    const double c = std::cos(yaw_rad), s = std::sin(yaw_rad);
    ground = std::min(ground, ground_d(north_m + c * f.x() - s * f.y(), east_m + s * f.x() + c * f.y()));
  }
  m.body.setQToFitTransform(m.state, SimTK::Transform(rot, SimTK::Vec3(north_m, east_m, ground - config_.gear_height_m)));
  m.body.setUToFitVelocity(m.state, SimTK::SpatialVec(SimTK::Vec3(0), SimTK::Vec3(0)));
  command_.fill(0.0);
  state_ = RigidState{};
  state_.rotor_omega.fill(0.0);
  m.inputs.thrust.fill(0.0);
  m.inputs.reaction.fill(0.0);
  gust_.setZero();
  step_count_ = 0;
  m.inputs.wind = config_.wind.steady_ned_m_s;
  m.system.realize(m.state, SimTK::Stage::Acceleration);
  for (int i = 0; i < kFreeU; ++i) m.udot[i] = m.state.getUDot()[i];
  publish_state();
}

void Airframe::set_ground(GroundFunction ground) {
  ground_ = std::move(ground);
  impl_->inputs.ground = ground_ ? &ground_ : nullptr;
}

double Airframe::ground_d(double north_m, double east_m) const {
  return ground_ ? ground_(north_m, east_m) : 0.0;
}

void Airframe::place(const Eigen::Vector3d& position_ned, const Eigen::Quaterniond& attitude) {
  Impl& m = *impl_;
  const Eigen::Quaterniond q = attitude.normalized();
  SimTK::Vector& sq = m.state.updQ();
  sq[0] = q.w();
  sq[1] = q.x();
  sq[2] = q.y();
  sq[3] = q.z();
  for (int i = 0; i < 3; ++i) sq[4 + i] = position_ned[i];
  SimTK::Vector& u = m.state.updU();
  for (int i = 0; i < kFreeU; ++i) u[i] = 0.0;
  lean_udot(m.udot);
  publish_state();
}

void Airframe::set_motor_commands(const std::array<double, kRotorCount>& u) {
  for (int i = 0; i < kRotorCount; ++i) {
    if (!(u[i] >= 0.0 && u[i] <= 1.0)) throw std::invalid_argument("motor command outside [0, 1]");
    command_[i] = u[i];
  }
}

void Airframe::update_wind() {
  const WindConfig& w = config_.wind;
  if (w.gust_std_m_s > 0.0) {
    const double a = kStepS / w.gust_tau_s;
    const double s = w.gust_std_m_s * std::sqrt(2.0 * a);
    for (int i = 0; i < 3; ++i) gust_[i] += -a * gust_[i] + s * normal_(rng_);
  }
  impl_->inputs.wind = w.steady_ned_m_s + gust_;
}

void Airframe::update_rotors() {
  Impl& m = *impl_;
  for (int i = 0; i < kRotorCount; ++i) {
    const double target = std::sqrt(command_[i]) * rotor_.omega_max;
    double& w = state_.rotor_omega[i];
    w += m.omega_alpha * (target - w);
    const double w2 = w * w;
    m.inputs.thrust[i] = rotor_.k_thrust * w2;
    m.inputs.reaction[i] = -rotor_spin_sign(i) * rotor_.k_torque * w2;
    state_.rotor_thrust[i] = m.inputs.thrust[i];
  }
}

// Newton-Euler of the free body, from the SimTK::State's q and u and the Simbody body's mass
// properties: udot = [I_G^-1 (tau - w x I_G w); F/m + g]. No realize, no allocation.
void Airframe::lean_udot(std::array<double, 6>& udot) const {
  const Impl& m = *impl_;
  const SimTK::Vector& q = m.state.getQ();
  const SimTK::Vector& u = m.state.getU();
  const Eigen::Matrix3d r = Eigen::Quaterniond(q[0], q[1], q[2], q[3]).toRotationMatrix();
  const Eigen::Vector3d p(q[4], q[5], q[6]);
  const Eigen::Vector3d w(u[0], u[1], u[2]);
  const Eigen::Vector3d v(u[3], u[4], u[5]);
  Eigen::Vector3d force, torque;
  compute_loads(m.inputs, r, p, v, w, force, torque);
  const Eigen::Matrix3d inertia_g = r * m.inertia_body * r.transpose();
  const Eigen::Vector3d wdot = r * m.inertia_body_inv * r.transpose() * (torque - w.cross(inertia_g * w));
  const Eigen::Vector3d vdot = force / config_.mass_kg + Eigen::Vector3d(0, 0, config_.gravity_m_s2);
  for (int i = 0; i < 3; ++i) {
    udot[i] = wdot[i];
    udot[3 + i] = vdot[i];
  }
}

void Airframe::step() {
  Impl& m = *impl_;
  update_rotors();
  update_wind();
  lean_udot(m.udot);
  // Semi-implicit Euler in place on the Simbody state: u += dt udot; q += dt qdot(u_new),
  // with the quaternion rate qdot = 1/2 (0, w_G) * q for an angular velocity in Ground.
  SimTK::Vector& u = m.state.updU();
  for (int i = 0; i < kFreeU; ++i) u[i] += kStepS * m.udot[i];
  const Eigen::Quaterniond wq(0.0, u[0], u[1], u[2]);
  SimTK::Vector& q = m.state.updQ();
  const Eigen::Quaterniond qq(q[0], q[1], q[2], q[3]);
  const Eigen::Quaterniond qd = wq * qq;
  q[0] += kStepS * 0.5 * qd.w();
  q[1] += kStepS * 0.5 * qd.x();
  q[2] += kStepS * 0.5 * qd.y();
  q[3] += kStepS * 0.5 * qd.z();
  for (int i = 0; i < 3; ++i) q[4 + i] += kStepS * u[3 + i];
  const double n = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
  for (int i = 0; i < 4; ++i) q[i] /= n;
  ++step_count_;
  m.state.setTime(static_cast<double>(step_count_) * kStepS);
  publish_state();
}

void Airframe::step_simbody() {
  Impl& m = *impl_;
  update_rotors();
  update_wind();
  // Simbody's own equations of motion at the Acceleration stage (its forward-dynamics operator
  // creates one temporary Vector inside, 2 heap blocks a step); qdot = N(q) u_new through
  // multiplyByN into a preallocated vector.
  m.state.invalidateAllCacheAtOrAbove(SimTK::Stage::Dynamics);
  m.system.realize(m.state, SimTK::Stage::Acceleration);
  m.udot_v = m.state.getUDot();
  for (int i = 0; i < kFreeU; ++i) m.udot[i] = m.udot_v[i];
  m.u_new = m.state.getU();
  for (int i = 0; i < kFreeU; ++i) m.u_new[i] += kStepS * m.udot[i];
  m.matter.multiplyByN(m.state, false, m.u_new, m.qdot_v);
  m.state.updU() = m.u_new;
  SimTK::Vector& q = m.state.updQ();
  for (int i = 0; i < kFreeQ; ++i) q[i] += kStepS * m.qdot_v[i];
  const double n = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
  for (int i = 0; i < 4; ++i) q[i] /= n;
  ++step_count_;
  m.state.setTime(static_cast<double>(step_count_) * kStepS);
  publish_state();
}

double Airframe::cross_check() {
  Impl& m = *impl_;
  std::array<double, 6> lean{};
  lean_udot(lean);
  m.state.invalidateAllCacheAtOrAbove(SimTK::Stage::Dynamics);
  m.system.realize(m.state, SimTK::Stage::Acceleration);
  const SimTK::Vector& ud = m.state.getUDot();
  double worst = 0.0;
  for (int i = 0; i < kFreeU; ++i) worst = std::max(worst, std::abs(ud[i] - lean[i]));
  return worst;
}

void Airframe::publish_state() {
  Impl& m = *impl_;
  const SimTK::Vector& q = m.state.getQ();
  const SimTK::Vector& u = m.state.getU();
  state_.time_us = step_count_ * kStepUs;
  state_.attitude = Eigen::Quaterniond(q[0], q[1], q[2], q[3]);
  state_.position_ned = {q[4], q[5], q[6]};
  const Eigen::Vector3d w_ground(u[0], u[1], u[2]);
  state_.velocity_ned = {u[3], u[4], u[5]};
  state_.acceleration_ned = {m.udot[3], m.udot[4], m.udot[5]};
  const Eigen::Matrix3d r = state_.attitude.toRotationMatrix();
  state_.angular_velocity_body = r.transpose() * w_ground;
  const Eigen::Vector3d g(0, 0, config_.gravity_m_s2);
  state_.specific_force_body = r.transpose() * (state_.acceleration_ned - g);
  state_.wind_ned = m.inputs.wind;
  state_.on_ground = m.inputs.on_ground;
  state_.contact_force_n = m.inputs.contact_force;
}

}  // namespace canopy::sitl
