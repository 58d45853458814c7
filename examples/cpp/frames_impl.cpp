// frames_impl.cpp -- a C++17 implementation of the agvloc `frames` capability,
// speaking the JSON-lines conformance protocol (conformance/protocol.md, version 1.0).
//
// The maths is that of Giacomazzo, Padova 2020:
//   - section 4.1.3, eqs 4.4-4.10: the marker-to-vehicle chain, with the print's errata
//     corrected (eq 4.4 lacks a minus; eqs 4.6-4.8 add the translations and multiply in the
//     wrong order; eq 4.10 has a stray R_t^t);
//   - Listing B.1: quaternion <-> matrix (element [2,1] is 2(yz + xw), not 2(yz - xw); the
//     matrix -> quaternion conversion uses Shepperd's method instead of dividing by 4w), and
//     the chapter-8 gates (planar angle, camera-marker distance, strict limits);
//   - roll/pitch/yaw as ROS tf: R = Rz(yaw) Ry(pitch) Rx(roll), tf's gimbal-lock choice.
//
// Conventions: R_a_b, t_a_b map frame a to frame b, p_b = R_a_b p_a + t_a_b; quaternions are
// (x, y, z, w); SI units, REP-103 frames.
//
// Build:  g++ -O2 -std=c++17 -Wall -Wextra -Werror frames_impl.cpp -o frames_impl
// Needs nlohmann/json 3.x (Debian/Ubuntu: nlohmann-json3-dev), header-only.

#include <nlohmann/json.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <exception>
#include <iostream>
#include <limits>
#include <set>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

using json = nlohmann::json;

namespace {

using Vec3 = std::array<double, 3>;
using Mat3 = std::array<Vec3, 3>;  // row-major: m[row][col]
using Quat = std::array<double, 4>;  // (x, y, z, w)

// A rotation must satisfy max|R^T R - I| <= 1e-6 and |det R - 1| <= 1e-6
// (agvloc.reference.validation.ROTATION_TOLERANCE).
constexpr double kRotationTolerance = 1e-6;
// Quaternions with a norm below this cannot be normalized (agvloc.reference.frames).
constexpr double kQuaternionNormMinimum = 1e-12;
// tf's gimbal-lock threshold on cos(pitch): 4 machine epsilons.
constexpr double kGimbalEps = 4.0 * std::numeric_limits<double>::epsilon();
constexpr double kPi = 3.14159265358979323846;

// ---------------------------------------------------------------------------------------------
// Errors: every rejection names the argument exactly as the operation's schema spells it.
// ---------------------------------------------------------------------------------------------

struct ProtocolError : std::runtime_error {
  std::string kind;
  std::string argument;  // empty: null
  ProtocolError(std::string kind_, std::string argument_, const std::string& message)
      : std::runtime_error(message), kind(std::move(kind_)), argument(std::move(argument_)) {}
};

[[noreturn]] void invalid(const std::string& argument, const std::string& message) {
  throw ProtocolError("invalid_argument", argument, message);
}

// ---------------------------------------------------------------------------------------------
// Decoding and validation of the protocol's values
// ---------------------------------------------------------------------------------------------

// A real number: a JSON number, or one of the strings "NaN", "Infinity", "-Infinity" that the
// protocol uses for non-finite values -- which are never valid inputs here.
double real(const json& value, const std::string& name) {
  if (value.is_number()) {  // false for booleans
    const double x = value.get<double>();
    if (!std::isfinite(x)) invalid(name, "number out of the float64 range");
    return x;
  }
  if (value.is_string()) {
    const auto& s = value.get_ref<const std::string&>();
    if (s == "NaN" || s == "Infinity" || s == "-Infinity") invalid(name, "non-finite value " + s);
  }
  invalid(name, "expected a number, got " + value.dump());
}

std::vector<double> real_list(const json& value, const std::string& name, std::size_t n) {
  if (!value.is_array() || value.size() != n) {
    invalid(name, "expected a list of " + std::to_string(n) + " numbers, got " + value.dump());
  }
  std::vector<double> out;
  out.reserve(n);
  for (const auto& item : value) out.push_back(real(item, name));
  return out;
}

Vec3 vec3(const json& value, const std::string& name) {
  const auto v = real_list(value, name, 3);
  return {v[0], v[1], v[2]};
}

Mat3 mat3(const json& value, const std::string& name) {
  if (!value.is_array() || value.size() != 3) invalid(name, "expected a 3x3 matrix");
  Mat3 m{};
  for (std::size_t i = 0; i < 3; ++i) {
    if (!value[i].is_array() || value[i].size() != 3) invalid(name, "expected a 3x3 matrix");
    for (std::size_t j = 0; j < 3; ++j) m[i][j] = real(value[i][j], name);
  }
  return m;
}

double det(const Mat3& r) {
  return r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1]) -
         r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0]) +
         r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
}

// A proper rotation: orthonormal (max |R^T R - I| <= 1e-6) with det +1 (within 1e-6).
Mat3 rotation(const json& value, const std::string& name) {
  const Mat3 r = mat3(value, name);
  double worst = 0.0;
  for (std::size_t i = 0; i < 3; ++i) {
    for (std::size_t j = 0; j < 3; ++j) {
      double dot = 0.0;  // (R^T R)[i][j]: column i . column j
      for (std::size_t k = 0; k < 3; ++k) dot += r[k][i] * r[k][j];
      worst = std::max(worst, std::fabs(dot - (i == j ? 1.0 : 0.0)));
    }
  }
  // `!(x <= tol)` also rejects a NaN from overflowing products of huge entries.
  if (!(worst <= kRotationTolerance)) invalid(name, "not orthonormal: not a rotation");
  if (!(std::fabs(det(r) - 1.0) <= kRotationTolerance)) {
    invalid(name, "determinant is not +1 (a reflection): not a rotation");
  }
  return r;
}

// A gate limit: finite and strictly positive.
double positive(const json& value, const std::string& name) {
  const double x = real(value, name);
  if (!(x > 0.0)) invalid(name, "must be positive, got " + value.dump());
  return x;
}

// Results must be finite: an overflow is blamed on the named input, never sent as null.
void check_finite(const Vec3& v, const std::string& name) {
  for (double x : v) {
    if (!std::isfinite(x)) invalid(name, "values so large that the result overflows float64");
  }
}

// ---------------------------------------------------------------------------------------------
// Linear algebra
// ---------------------------------------------------------------------------------------------

Mat3 transpose(const Mat3& a) {
  Mat3 t{};
  for (std::size_t i = 0; i < 3; ++i)
    for (std::size_t j = 0; j < 3; ++j) t[i][j] = a[j][i];
  return t;
}

Mat3 matmul(const Mat3& a, const Mat3& b) {
  Mat3 c{};
  for (std::size_t i = 0; i < 3; ++i)
    for (std::size_t j = 0; j < 3; ++j)
      c[i][j] = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
  return c;
}

Vec3 matvec(const Mat3& a, const Vec3& v) {
  Vec3 out{};
  for (std::size_t i = 0; i < 3; ++i) out[i] = a[i][0] * v[0] + a[i][1] * v[1] + a[i][2] * v[2];
  return out;
}

Vec3 add(const Vec3& a, const Vec3& b) { return {a[0] + b[0], a[1] + b[1], a[2] + b[2]}; }
Vec3 sub(const Vec3& a, const Vec3& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
Vec3 neg(const Vec3& a) { return {-a[0], -a[1], -a[2]}; }

// A rigid transform (R_a_b, t_a_b): p_b = R_a_b p_a + t_a_b (thesis eq 3.8).
struct Pose {
  Mat3 R;
  Vec3 t;
};

// Composition, thesis 4.1.3: (b -> c) after (a -> b) is a -> c,
// R_a_c = R_b_c R_a_b, t_a_c = R_b_c t_a_b + t_b_c (the 4x4 product M_a_c = M_b_c M_a_b).
Pose compose(const Pose& b_c, const Pose& a_b) {
  return {matmul(b_c.R, a_b.R), add(matvec(b_c.R, a_b.t), b_c.t)};
}

// Inverse, eqs 4.4-4.5: R_b_a = R_a_b^T, t_b_a = -R_a_b^T t_a_b.
Pose invert(const Pose& a_b) {
  const Mat3 rt = transpose(a_b.R);
  return {rt, neg(matvec(rt, a_b.t))};
}

// Eqs 4.4-4.5, corrected: R_v_c = R_c_v^T, t_v_c = -R_c_v^T t_c_v (the print lacks the minus).
Pose vehicle_in_camera(const Pose& c_v) { return invert(c_v); }

// Eqs 4.6-4.8, corrected: R_v_t = R_t_c^T R_v_c, t_v_t = R_t_c^T (t_v_c - t_t_c).
// (The print adds T_t^c + T_v^c and multiplies (R_c^v)^T (R_t^c)^T in the wrong order.)
Pose vehicle_in_marker(const Pose& t_c, const Pose& v_c) {
  const Mat3 rt = transpose(t_c.R);
  return {matmul(rt, v_c.R), matvec(rt, sub(v_c.t, t_c.t))};
}

// Eqs 4.9-4.10, corrected: t_v_w = t_t_w + R_t_w t_v_t, R_v_w = R_t_w R_v_t (eq 4.10's
// stray R_t^t dropped).
Pose vehicle_in_world(const Pose& t_w, const Pose& v_t) { return compose(t_w, v_t); }

// The whole chain 4.4-4.10: M_v_w = M_t_w M_t_c^-1 M_c_v^-1.
Pose vehicle_pose_from_marker(const Pose& t_c, const Pose& c_v, const Pose& t_w) {
  return vehicle_in_world(t_w, vehicle_in_marker(t_c, vehicle_in_camera(c_v)));
}

// ---------------------------------------------------------------------------------------------
// Quaternions (Listing B.1, corrected) and roll/pitch/yaw (ROS tf)
// ---------------------------------------------------------------------------------------------

// Rotation matrix of (x, y, z, w), normalized first: s = 2/|q|^2 folds the normalization in.
// Listing B.1 prints element [2][1] as 2(yz - xw); the rotation has 2(yz + xw).
Mat3 quaternion_to_matrix(const Quat& q) {
  const double x = q[0], y = q[1], z = q[2], w = q[3];
  const double norm2 = x * x + y * y + z * z + w * w;
  if (!std::isfinite(norm2)) invalid("q", "values so large that the norm overflows float64");
  if (norm2 < kQuaternionNormMinimum * kQuaternionNormMinimum) {
    invalid("q", "zero quaternion (norm < 1e-12) is not a rotation");
  }
  const double s = 2.0 / norm2;
  const double xs = x * s, ys = y * s, zs = z * s;
  const double wx = w * xs, wy = w * ys, wz = w * zs;
  const double xx = x * xs, xy = x * ys, xz = x * zs;
  const double yy = y * ys, yz = y * zs, zz = z * zs;
  return {{{1.0 - (yy + zz), xy - wz, xz + wy},
           {xy + wz, 1.0 - (xx + zz), yz - wx},
           {xz - wy, yz + wx, 1.0 - (xx + yy)}}};
}

// Quaternion of a rotation, Shepperd's method: of 4x^2 = 1 + 2R00 - tr, 4y^2 = 1 + 2R11 - tr,
// 4z^2 = 1 + 2R22 - tr, 4w^2 = 1 + tr take the largest (>= 1), its root, and the other three
// components from the off-diagonal sums/differences divided by it. Accurate at 180 degrees,
// where Listing B.1's division by 4w fails. Canonical sign: w > 0, or w == 0 and the first
// non-zero of x, y, z positive.
Quat matrix_to_quaternion(const Mat3& r) {
  const double trace = r[0][0] + r[1][1] + r[2][2];
  const std::array<double, 4> squares = {1.0 + 2.0 * r[0][0] - trace, 1.0 + 2.0 * r[1][1] - trace,
                                         1.0 + 2.0 * r[2][2] - trace, 1.0 + trace};
  std::size_t k = 0;
  for (std::size_t i = 1; i < 4; ++i)
    if (squares[i] > squares[k]) k = i;
  const double d21 = r[2][1] - r[1][2];  // 4wx
  const double d02 = r[0][2] - r[2][0];  // 4wy
  const double d10 = r[1][0] - r[0][1];  // 4wz
  const double s10 = r[1][0] + r[0][1];  // 4xy
  const double s02 = r[0][2] + r[2][0];  // 4xz
  const double s21 = r[2][1] + r[1][2];  // 4yz
  // Row k: (4 q_k q_j) for j = x, y, z, w.
  const std::array<Quat, 4> rows = {{{squares[0], s10, s02, d21},
                                     {s10, squares[1], s21, d02},
                                     {s02, s21, squares[2], d10},
                                     {d21, d02, d10, squares[3]}}};
  const double inv = 0.5 / std::sqrt(squares[k]);
  Quat q{};
  for (std::size_t j = 0; j < 4; ++j) q[j] = rows[k][j] * inv;
  // Renormalize away the rounding (and the 1e-6 tolerance of near-rotations).
  const double n = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
  for (double& c : q) c /= n;
  const double lead = q[0] != 0.0 ? q[0] : (q[1] != 0.0 ? q[1] : q[2]);
  if (q[3] < 0.0 || (q[3] == 0.0 && lead < 0.0))
    for (double& c : q) c = -c;
  return q;
}

// R = Rz(yaw) Ry(pitch) Rx(roll) (ROS tf `sxyz`, scipy from_euler('xyz')).
Mat3 rpy_to_matrix(const Vec3& rpy) {
  const double cr = std::cos(rpy[0]), sr = std::sin(rpy[0]);
  const double cp = std::cos(rpy[1]), sp = std::sin(rpy[1]);
  const double cy = std::cos(rpy[2]), sy = std::sin(rpy[2]);
  return {{{cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr},
           {sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr},
           {-sp, cp * sr, cp * cr}}};
}

// Roll, pitch, yaw with R = Rz Ry Rx; pitch = atan2(-R20, hypot(R00, R10)). At gimbal lock
// (cos pitch <= 4 eps) tf's choice: yaw = 0, roll = atan2(-R12, R11). Angles in (-pi, pi].
Vec3 matrix_to_rpy(const Mat3& r) {
  const double cos_pitch = std::hypot(r[0][0], r[1][0]);
  const bool locked = cos_pitch <= kGimbalEps;
  double roll = locked ? std::atan2(-r[1][2], r[1][1]) : std::atan2(r[2][1], r[2][2]);
  const double pitch = std::atan2(-r[2][0], cos_pitch);
  double yaw = locked ? 0.0 : std::atan2(r[1][0], r[0][0]);
  if (roll <= -kPi) roll = kPi;
  if (yaw <= -kPi) yaw = kPi;
  return {roll, pitch, yaw};
}

// Listing B.1's "planar angle": |pitch| of the camera orientation in the marker frame,
// R_c_t = R_t_c^T, i.e. asin(|R_c_t[2][0]|) = asin(|R_t_c[0][2]|), in [0, pi/2].
double planar_angle(const Mat3& r_t_c) {
  return std::asin(std::min(std::fabs(r_t_c[0][2]), 1.0));
}

// ---------------------------------------------------------------------------------------------
// JSON encoding of results
// ---------------------------------------------------------------------------------------------

json to_json(const Mat3& m) {
  return json::array({json::array({m[0][0], m[0][1], m[0][2]}),
                      json::array({m[1][0], m[1][1], m[1][2]}),
                      json::array({m[2][0], m[2][1], m[2][2]})});
}

json to_json(const Vec3& v) { return json::array({v[0], v[1], v[2]}); }

// ---------------------------------------------------------------------------------------------
// Operations
// ---------------------------------------------------------------------------------------------

// Checks that args is an object with no property outside the schema's.
void expect_args(const json& args, const std::vector<std::string>& names) {
  if (!args.is_object()) invalid("args", "args must be an object");
  const std::set<std::string> known(names.begin(), names.end());
  for (const auto& item : args.items()) {
    if (known.count(item.key()) == 0) invalid(item.key(), "unknown argument");
  }
}

// One argument; a missing one is reported when its turn comes, in the schema's order.
const json& arg(const json& args, const std::string& name) {
  const auto it = args.find(name);
  if (it == args.end()) invalid(name, "missing argument");
  return *it;
}

Pose pose(const json& args, const std::string& r_name, const std::string& t_name) {
  Mat3 r = rotation(arg(args, r_name), r_name);
  return {r, vec3(arg(args, t_name), t_name)};
}

json pose_result(const Pose& p, const std::string& r_name, const std::string& t_name,
                 const std::string& blame) {
  check_finite(p.t, blame);
  return {{r_name, to_json(p.R)}, {t_name, to_json(p.t)}};
}

json run(const std::string& op, const json& args) {
  if (op == "quaternion_to_matrix") {
    expect_args(args, {"q"});
    const auto q = real_list(arg(args, "q"), "q", 4);
    return {{"R", to_json(quaternion_to_matrix({q[0], q[1], q[2], q[3]}))}};
  }
  if (op == "matrix_to_quaternion") {
    expect_args(args, {"R"});
    const Quat q = matrix_to_quaternion(rotation(arg(args, "R"), "R"));
    return {{"q", json::array({q[0], q[1], q[2], q[3]})}};
  }
  if (op == "rpy_to_matrix") {
    expect_args(args, {"rpy"});
    return {{"R", to_json(rpy_to_matrix(vec3(arg(args, "rpy"), "rpy")))}};
  }
  if (op == "matrix_to_rpy") {
    expect_args(args, {"R"});
    return {{"rpy", to_json(matrix_to_rpy(rotation(arg(args, "R"), "R")))}};
  }
  if (op == "compose") {
    expect_args(args, {"R_b_c", "t_b_c", "R_a_b", "t_a_b"});
    const Pose b_c = pose(args, "R_b_c", "t_b_c");
    const Pose a_b = pose(args, "R_a_b", "t_a_b");
    return pose_result(compose(b_c, a_b), "R_a_c", "t_a_c", "t_a_b");
  }
  if (op == "invert") {
    expect_args(args, {"R_a_b", "t_a_b"});
    return pose_result(invert(pose(args, "R_a_b", "t_a_b")), "R_b_a", "t_b_a", "t_a_b");
  }
  if (op == "apply_transform") {
    // Eq 3.8: p_b = R_a_b p_a + t_a_b for N >= 1 points given as [[x, y, z], ...].
    expect_args(args, {"R_a_b", "t_a_b", "points_a"});
    const Pose a_b = pose(args, "R_a_b", "t_a_b");
    const json& pts = arg(args, "points_a");
    if (!pts.is_array() || pts.empty()) invalid("points_a", "expected a list of N >= 1 points");
    json out = json::array();
    for (const auto& p : pts) {
      const Vec3 pb = add(matvec(a_b.R, vec3(p, "points_a")), a_b.t);
      check_finite(pb, "points_a");
      out.push_back(to_json(pb));
    }
    return {{"points_b", out}};
  }
  if (op == "vehicle_in_camera") {
    expect_args(args, {"R_c_v", "t_c_v"});
    return pose_result(vehicle_in_camera(pose(args, "R_c_v", "t_c_v")), "R_v_c", "t_v_c",
                       "t_c_v");
  }
  if (op == "vehicle_in_marker") {
    expect_args(args, {"R_t_c", "t_t_c", "R_v_c", "t_v_c"});
    const Pose t_c = pose(args, "R_t_c", "t_t_c");
    const Pose v_c = pose(args, "R_v_c", "t_v_c");
    return pose_result(vehicle_in_marker(t_c, v_c), "R_v_t", "t_v_t", "t_v_c");
  }
  if (op == "vehicle_in_world") {
    expect_args(args, {"R_t_w", "t_t_w", "R_v_t", "t_v_t"});
    const Pose t_w = pose(args, "R_t_w", "t_t_w");
    const Pose v_t = pose(args, "R_v_t", "t_v_t");
    return pose_result(vehicle_in_world(t_w, v_t), "R_v_w", "t_v_w", "t_v_t");
  }
  if (op == "vehicle_pose_from_marker" || op == "gated_vehicle_pose") {
    const bool gated = op == "gated_vehicle_pose";
    std::vector<std::string> names = {"R_t_c", "t_t_c", "R_c_v", "t_c_v", "R_t_w", "t_t_w"};
    if (gated) {
      names.push_back("max_planar_angle");
      names.push_back("max_distance");
    }
    expect_args(args, names);
    const Pose t_c = pose(args, "R_t_c", "t_t_c");
    const Pose c_v = pose(args, "R_c_v", "t_c_v");
    const Pose t_w = pose(args, "R_t_w", "t_t_w");
    if (!gated) return pose_result(vehicle_pose_from_marker(t_c, c_v, t_w), "R_v_w", "t_v_w",
                                   "t_t_c");
    const double max_angle = positive(arg(args, "max_planar_angle"), "max_planar_angle");
    const double max_dist = positive(arg(args, "max_distance"), "max_distance");
    // Chapter-8 gates (Listing B.1 line 61, section 8.1.2): accept when the planar angle is
    // strictly below its limit and the camera-marker distance |t_t_c| strictly below its
    // limit; the first failing gate is reported, planar_angle before distance.
    // (Listing B.1 tests a box |t_v_t[i]| < limit on the vehicle; the text's "distance between
    // tags and cameras" is what is used, as in reference/frames.py.)
    const double angle = planar_angle(t_c.R);
    const double dist = std::hypot(t_c.t[0], t_c.t[1], t_c.t[2]);
    if (!std::isfinite(dist)) invalid("t_t_c", "values so large that |t_t_c| overflows float64");
    json result = {{"planar_angle", angle}, {"distance", dist}};
    const char* gate = nullptr;
    if (!(angle < max_angle)) {
      gate = "planar_angle";
    } else if (!(dist < max_dist)) {
      gate = "distance";
    }
    if (gate != nullptr) {
      result["accepted"] = false;
      result["gate"] = gate;
      result["R_v_w"] = nullptr;
      result["t_v_w"] = nullptr;
      return result;
    }
    const Pose v_w = vehicle_pose_from_marker(t_c, c_v, t_w);
    check_finite(v_w.t, "t_t_c");
    result["accepted"] = true;
    result["gate"] = nullptr;
    result["R_v_w"] = to_json(v_w.R);
    result["t_v_w"] = to_json(v_w.t);
    return result;
  }
  throw ProtocolError("unsupported", "", "unknown operation " + json(op).dump());
}

json error_json(const std::string& kind, const std::string& argument,
                const std::string& message) {
  json err = {{"kind", kind}, {"message", message}};
  err["argument"] = argument.empty() ? json(nullptr) : json(argument);
  return {{"error", err}};
}

}  // namespace

int main() {
  std::ios::sync_with_stdio(false);
  std::string line;
  while (std::getline(std::cin, line)) {
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;  // blank line
    json reply;
    json id = nullptr;
    bool stop = false;
    try {
      // Strict JSON: the bare tokens NaN / Infinity are refused by the parser.
      const json request = json::parse(line);
      if (!request.is_object()) invalid("request", "a request must be a JSON object");
      if (request.contains("id")) id = request["id"];
      if (!request.contains("op") || !request["op"].is_string()) {
        invalid("op", "a request needs an \"op\" string");
      }
      const std::string op = request["op"].get<std::string>();
      const json args = request.contains("args") ? request["args"] : json::object();
      if (op == "hello") {
        reply = {{"result",
                  {{"name", "agvloc-frames-cpp"},
                   {"version", "1.0.0"},
                   {"protocol_version", "1.0"},
                   {"capabilities", json::array({"frames"})}}}};
      } else if (op == "stop") {
        reply = {{"result", json::object()}};
        stop = true;
      } else {
        reply = {{"result", run(op, args)}};
      }
    } catch (const ProtocolError& e) {
      reply = error_json(e.kind, e.argument, e.what());
    } catch (const json::parse_error& e) {
      reply = error_json("invalid_argument", "request", std::string("not JSON: ") + e.what());
    } catch (const std::exception& e) {  // a json type_error from garbage, anything else
      reply = error_json("invalid_argument", "args", e.what());
    } catch (...) {
      reply = error_json("invalid_argument", "args", "unexpected failure");
    }
    reply["id"] = id;
    // Replace bad UTF-8 from garbage input rather than throwing while printing.
    std::cout << reply.dump(-1, ' ', false, json::error_handler_t::replace) << '\n'
              << std::flush;
    if (stop) return 0;
  }
  return 0;
}
