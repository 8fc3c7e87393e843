// Airframe JSON loader: every key optional, unknown keys and bad values rejected by name.
#include <nlohmann/json.hpp>

#include <cmath>
#include <fstream>
#include <functional>
#include <map>
#include <sstream>

#include "sitl/airframe/airframe.hpp"

namespace canopy::sitl {
namespace {

using nlohmann::json;

[[noreturn]] void fail(const std::string& key, const std::string& what) {
  throw ConfigError("airframe: '" + key + "' " + what);
}

double number(const json& v, const std::string& key) {
  if (!v.is_number()) fail(key, "must be a number (got " + v.dump() + ")");
  const double d = v.get<double>();
  if (!std::isfinite(d)) fail(key, "must be finite");
  return d;
}

Eigen::Vector3d vec3(const json& v, const std::string& key) {
  if (!v.is_array() || v.size() != 3) fail(key, "must be an array of 3 numbers (got " + v.dump() + ")");
  return {number(v[0], key + "[0]"), number(v[1], key + "[1]"), number(v[2], key + "[2]")};
}

// The physical range of one value: a refusal names the key, the value and the rule,
// e.g. "airframe: 'mass_kg' 1e+09: must be within 0.05..20 kg".
void within(double v, const std::string& key, double lo, double hi, const char* unit) {
  if (v >= lo && v <= hi) return;   // false for NaN too
  std::ostringstream s;
  s << v << ": must be within " << lo << ".." << hi << " " << unit;
  fail(key, s.str());
}

}  // namespace

// Ranges: a multirotor from a 50 g micro to a 20 kg heavy lifter, on Earth-like planets; the
// fixed 1 ms step bounds the motor lag and the ground stiffness from below and above.
void validate(const AirframeConfig& c) {
  within(c.mass_kg, "mass_kg", 0.05, 20.0, "kg");
  within(c.arm_m, "arm_m", 0.03, 2.0, "m");
  for (int i = 0; i < 3; ++i) within(c.body_box_m[i], "body_box_m[" + std::to_string(i) + "]", 0.005, 2.0, "m");
  within(c.motor_mass_kg, "motor_mass_kg", 0.0, 2.0, "kg");
  if (kRotorCount * c.motor_mass_kg >= c.mass_kg) fail("motor_mass_kg", "four motors must weigh less than mass_kg");
  within(c.prop_diameter_m, "prop_diameter_m", 0.02, 1.5, "m");
  within(c.thrust_coefficient, "thrust_coefficient", 0.001, 1.0, "(C_T)");
  within(c.power_coefficient, "power_coefficient", 0.001, 1.0, "(C_P)");
  within(c.max_rpm, "max_rpm", 100.0, 100000.0, "rpm");
  within(c.air_density_kg_m3, "air_density_kg_m3", 0.05, 2.0, "kg/m^3");
  within(c.motor_time_constant_s, "motor_time_constant_s", 0.002, 1.0, "s (the step is 1 ms)");
  within(c.drag_linear_n_per_m_s, "drag_linear_n_per_m_s", 0.0, 20.0, "N/(m/s)");
  within(c.drag_quadratic_n_per_m2_s2, "drag_quadratic_n_per_m2_s2", 0.0, 20.0, "N/(m/s)^2");
  within(c.angular_drag_nm_per_rad_s, "angular_drag_nm_per_rad_s", 0.0, 1.0, "N m/(rad/s)");
  within(c.gear_height_m, "gear_height_m", 0.005, 1.0, "m");
  within(c.contact_stiffness_n_per_m, "contact_stiffness_n_per_m", 10.0, 1.0e6, "N/m");
  // Explicit 1 ms steps stay stable for omega_n*dt well below 1 (per-foot mass ~ mass/4).
  if (std::sqrt(c.contact_stiffness_n_per_m / (c.mass_kg / 4.0)) * 0.001 > 0.5)
    fail("contact_stiffness_n_per_m", "too stiff for a 1 ms step with this mass");
  within(c.contact_damping_n_s_per_m, "contact_damping_n_s_per_m", 0.0, 1.0e4, "N s/m");
  within(c.friction_coefficient, "friction_coefficient", 0.0, 5.0, "");
  within(c.friction_damping_n_s_per_m, "friction_damping_n_s_per_m", 0.0, 1.0e4, "N s/m");
  within(c.gravity_m_s2, "gravity_m_s2", 1.0, 30.0, "m/s^2");
  for (int i = 0; i < 3; ++i)
    within(c.wind.steady_ned_m_s[i], "wind.steady_ned_m_s[" + std::to_string(i) + "]", -kMaxWindMS, kMaxWindMS, "m/s");
  within(c.wind.gust_std_m_s, "wind.gust_std_m_s", 0.0, kMaxGustStdMS, "m/s");
  within(c.wind.gust_tau_s, "wind.gust_tau_s", 0.01, 3600.0, "s");
  within(c.battery.cells, "battery.cells", 1, 14, "cells in series (1S..14S)");
  if (c.battery.cells != std::floor(c.battery.cells)) fail("battery.cells", "must be a whole number of cells");
  within(c.battery.capacity_mah, "battery.capacity_mah", 50.0, 100000.0, "mAh");
  within(c.battery.internal_resistance_ohm, "battery.internal_resistance_ohm", 0.0, 1.0, "ohm");
}

AirframeConfig parse_airframe_json(const std::string& text) {
  json doc;
  try {
    doc = json::parse(text);
  } catch (const json::out_of_range& e) {   // a number beyond a double, like 1e400
    throw ConfigError(std::string("airframe: a number does not fit a double (") + e.what() + ")");
  } catch (const json::exception& e) {
    throw ConfigError(std::string("airframe: not valid JSON: ") + e.what());
  }
  if (!doc.is_object()) throw ConfigError("airframe: the file must hold a JSON object");
  AirframeConfig c;
  using Setter = std::function<void(const json&, const std::string&)>;
  auto num = [](double& field) { return Setter([&field](const json& v, const std::string& k) { field = number(v, k); }); };
  auto v3 = [](Eigen::Vector3d& field) { return Setter([&field](const json& v, const std::string& k) { field = vec3(v, k); }); };
  const std::map<std::string, Setter> top = {
      {"mass_kg", num(c.mass_kg)},
      {"arm_m", num(c.arm_m)},
      {"body_box_m", v3(c.body_box_m)},
      {"motor_mass_kg", num(c.motor_mass_kg)},
      {"prop_diameter_m", num(c.prop_diameter_m)},
      {"thrust_coefficient", num(c.thrust_coefficient)},
      {"power_coefficient", num(c.power_coefficient)},
      {"max_rpm", num(c.max_rpm)},
      {"air_density_kg_m3", num(c.air_density_kg_m3)},
      {"motor_time_constant_s", num(c.motor_time_constant_s)},
      {"drag_linear_n_per_m_s", num(c.drag_linear_n_per_m_s)},
      {"drag_quadratic_n_per_m2_s2", num(c.drag_quadratic_n_per_m2_s2)},
      {"angular_drag_nm_per_rad_s", num(c.angular_drag_nm_per_rad_s)},
      {"gear_height_m", num(c.gear_height_m)},
      {"contact_stiffness_n_per_m", num(c.contact_stiffness_n_per_m)},
      {"contact_damping_n_s_per_m", num(c.contact_damping_n_s_per_m)},
      {"friction_coefficient", num(c.friction_coefficient)},
      {"friction_damping_n_s_per_m", num(c.friction_damping_n_s_per_m)},
      {"gravity_m_s2", num(c.gravity_m_s2)},
  };
  const std::map<std::string, Setter> wind = {
      {"steady_ned_m_s", v3(c.wind.steady_ned_m_s)},
      {"gust_std_m_s", num(c.wind.gust_std_m_s)},
      {"gust_tau_s", num(c.wind.gust_tau_s)},
  };
  const std::map<std::string, Setter> battery = {
      {"cells", num(c.battery.cells)},
      {"capacity_mah", num(c.battery.capacity_mah)},
      {"internal_resistance_ohm", num(c.battery.internal_resistance_ohm)},
  };
  for (const auto& [key, value] : doc.items()) {
    if (key == "battery") {
      if (!value.is_object()) fail("battery", "must be an object");
      for (const auto& [bk, bv] : value.items()) {
        const auto it = battery.find(bk);
        if (it == battery.end()) fail("battery." + bk, "is not a known key");
        it->second(bv, "battery." + bk);
      }
      continue;
    }
    if (key == "wind") {
      if (!value.is_object()) fail("wind", "must be an object");
      for (const auto& [wk, wv] : value.items()) {
        const auto it = wind.find(wk);
        if (it == wind.end()) fail("wind." + wk, "is not a known key");
        it->second(wv, "wind." + wk);
      }
      continue;
    }
    if (key == "comment") continue;  // free text for humans
    const auto it = top.find(key);
    if (it == top.end()) fail(key, "is not a known key");
    it->second(value, key);
  }
  validate(c);
  return c;
}

AirframeConfig load_airframe_file(const std::string& path) {
  std::ifstream f(path);
  if (!f) throw ConfigError("airframe: cannot open '" + path + "'");
  std::stringstream ss;
  ss << f.rdbuf();
  try {
    return parse_airframe_json(ss.str());
  } catch (const ConfigError& e) {
    throw ConfigError(path + ": " + e.what());
  }
}

}  // namespace canopy::sitl
