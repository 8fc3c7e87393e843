// gcs: heartbeat, parameter protocol and the outgoing frame queue. See gcs.hpp.
#include "firmware/gcs/gcs.hpp"

#include <cmath>
#include <cstdio>
#include <cstring>
#include <string_view>

namespace canopy::gcs {
namespace {

namespace mav = canopy::mavlink;

constexpr float kInt32Limit = 2147483648.0f;   // 2^31: first float outside int32

std::string_view param_name(const char (&id)[mav::kParamIdLen]) {
  std::size_t n = 0;
  while (n < mav::kParamIdLen && id[n] != '\0') ++n;   // 16 characters carry no NUL
  return {id, n};
}

}  // namespace

uint8_t mav_param_type(params::Type t) {
  switch (t) {
    case params::Type::kInt32: return mav::kParamTypeInt32;
    case params::Type::kFloat: return mav::kParamTypeReal32;
    case params::Type::kBool:
    case params::Type::kEnum: return mav::kParamTypeUint8;
  }
  return mav::kParamTypeInt32;
}

Link::Link(params::ParamStore& store, const Config& cfg) : store_(store), cfg_(cfg) {
  for (std::size_t i = 0; i < kStreams.size(); ++i) interval_us_[i] = kStreams[i].default_interval_us;
}

void Link::send_frame(const mav::MessageInfo& info, const void* msg) {
  if (count_ == queue_.size()) {
    stats_.queue_full.bump();
    return;
  }
  Slot& slot = queue_[(head_ + count_) % queue_.size()];
  const auto n = mav::encode_frame(info, msg, {seq_, cfg_.sysid, cfg_.compid}, slot.bytes);
  CANOPY_ASSERT(n.has_value());   // every slot holds kMaxFrameLen bytes
  slot.len = *n;
  ++seq_;
  ++count_;
}

std::span<const uint8_t> Link::next_frame() {
  if (count_ == 0) return {};
  const Slot& slot = queue_[head_];
  head_ = (head_ + 1) % queue_.size();
  --count_;
  return {slot.bytes.data(), slot.len};
}

void Link::receive(std::span<const uint8_t> bytes, uint64_t now_us) {
  now_us_ = now_us;
  parser_.feed(bytes, [this](const mav::Frame& f) { handle(f); });
}

void Link::end_of_input() {
  parser_.flush([this](const mav::Frame& f) { handle(f); });
}

void Link::send_heartbeat(const VehicleState& v) {
  mav::Heartbeat hb{};
  hb.type = mav::kMavTypeQuadrotor;
  hb.autopilot = mav::kMavAutopilotGeneric;
  hb.base_mode = static_cast<uint8_t>(mav::kModeFlagCustomModeEnabled | (v.armed ? mav::kModeFlagSafetyArmed : 0));
  hb.custom_mode = v.custom_mode;
  hb.system_status = v.system_status;
  hb.mavlink_version = mav::kMavlinkVersion;
  send(hb);
  stats_.heartbeats_sent.bump();
}

int64_t Link::interval_us(uint32_t msgid) const {
  if (msgid == mav::Heartbeat::kId) return static_cast<int64_t>(kHeartbeatPeriodUs);
  for (std::size_t i = 0; i < kStreams.size(); ++i) {
    if (kStreams[i].msgid == msgid) return interval_us_[i];
  }
  return -1;
}

void Link::update(const VehicleState& v, uint64_t now_us) {
  watch_status();
  update_offboard(now_us);
  update_mission(now_us);
  if (!heartbeat_sent_ || now_us >= next_heartbeat_us_) {
    if (vehicle_ == nullptr || !send_stream(mav::Heartbeat::kId)) send_heartbeat(v);
    heartbeat_sent_ = true;
    next_heartbeat_us_ = now_us + kHeartbeatPeriodUs;
  }
  // Streams, round robin from where the last update stopped, at most kStreamsPerUpdate each time
  // and never the last free queue slots (replies to the ground station go first).
  std::size_t sent = 0;
  for (std::size_t k = 0; k < kStreams.size() && feeds_ != nullptr && sent < kStreamsPerUpdate; ++k) {
    const std::size_t i = (stream_next_ + k) % kStreams.size();
    if (interval_us_[i] == 0 || now_us < next_due_us_[i] || count_ + kStreamsPerUpdate >= queue_.size()) continue;
    if (send_stream(kStreams[i].msgid)) {
      stats_.stream_frames.bump();
      ++sent;
    }
    // Keep the phase (a pump period coarser than the interval must not slow the stream); after a
    // stall of more than one interval, start again from now rather than send a burst.
    next_due_us_[i] += interval_us_[i];
    if (next_due_us_[i] <= now_us) next_due_us_[i] = now_us + interval_us_[i];
    stream_next_ = i + 1;
  }
  pump_logs();
  for (std::size_t k = 0; k < kParamsPerUpdate && listing_ && count_ < queue_.size(); ++k) {
    send_param(list_next_++);
    if (list_next_ >= store_.size()) listing_ = false;
  }
}

void Link::status_text(uint8_t severity, const char* text) {
  std::size_t len = 0;
  while (len < kMaxTextLen && text[len] != '\0') ++len;
  const bool chunked = len > mav::kStatusTextLen;
  if (chunked && ++text_id_ == 0) text_id_ = 1;   // id 0 means "not chunked"
  for (std::size_t at = 0, chunk = 0; chunk == 0 || at < len; at += mav::kStatusTextLen, ++chunk) {
    mav::StatusText st{};
    st.severity = severity;
    st.id = chunked ? text_id_ : 0;
    st.chunk_seq = static_cast<uint8_t>(chunk);
    for (std::size_t n = 0; n < mav::kStatusTextLen && at + n < len; ++n) st.text[n] = text[at + n];
    send(st);
  }
}

bool Link::for_us(uint8_t target_system, uint8_t target_component) const {
  const bool sys = target_system == cfg_.sysid || target_system == kSysIdBroadcast;
  const bool comp = target_component == cfg_.compid || target_component == kCompIdAll;
  return sys && comp;
}

void Link::send_param(std::size_t index) {
  const params::ParamDef& d = store_.def(index);
  mav::ParamValue pv{};
  for (std::size_t i = 0; i < mav::kParamIdLen && d.name[i] != '\0'; ++i) pv.param_id[i] = d.name[i];
  switch (d.type) {
    case params::Type::kFloat: pv.param_value = store_.get_float(d.name).value(); break;
    case params::Type::kInt32: pv.param_value = static_cast<float>(store_.get_int(d.name).value()); break;
    case params::Type::kBool: pv.param_value = store_.get_bool(d.name).value() ? 1.0f : 0.0f; break;
    case params::Type::kEnum: pv.param_value = static_cast<float>(store_.get_enum(d.name).value()); break;
  }
  pv.param_type = mav_param_type(d.type);
  pv.param_count = static_cast<uint16_t>(store_.size());
  pv.param_index = static_cast<uint16_t>(index);
  send(pv);
  stats_.param_values_sent.bump();
}

void Link::handle(const mav::Frame& f) {
  if (handle_offboard(f) || handle_mission(f)) return;
  switch (f.msgid) {
    case mav::Heartbeat::kId: return;   // the ground station's presence; nothing to answer
    case mav::ParamRequestList::kId: {
      mav::ParamRequestList m{};
      (void)mav::decode(f, m);
      if (!for_us(m.target_system, m.target_component)) break;
      listing_ = store_.size() > 0;
      list_next_ = 0;
      return;
    }
    case mav::ParamRequestRead::kId: {
      mav::ParamRequestRead m{};
      (void)mav::decode(f, m);
      if (!for_us(m.target_system, m.target_component)) break;
      char text[mav::kStatusTextLen + 1];
      if (m.param_index >= 0) {
        if (static_cast<std::size_t>(m.param_index) < store_.size()) {
          send_param(static_cast<std::size_t>(m.param_index));
          return;
        }
        std::snprintf(text, sizeof text, "param read: no index %d (%zu params)", m.param_index, store_.size());
      } else {
        const std::string_view name = param_name(m.param_id);
        if (const auto idx = store_.index_of(name)) {
          send_param(*idx);
          return;
        }
        std::snprintf(text, sizeof text, "param read: no parameter '%.*s'", static_cast<int>(name.size()),
                      name.data());
      }
      stats_.unknown_params.bump();
      status_text(mav::kSeverityWarning, text);
      return;
    }
    case mav::ParamSet::kId: {
      mav::ParamSet m{};
      (void)mav::decode(f, m);
      if (!for_us(m.target_system, m.target_component)) break;
      on_param_set(m);
      return;
    }
    case mav::CommandLong::kId: {
      mav::CommandLong m{};
      (void)mav::decode(f, m);
      if (!for_us(m.target_system, m.target_component)) break;
      on_command({m.command, {m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7}, f.sysid,
                  f.compid});
      return;
    }
    case mav::ManualControl::kId: {
      mav::ManualControl m{};
      (void)mav::decode(f, m);
      if (m.target != cfg_.sysid) break;
      on_manual_control(m, now_us_);
      return;
    }
    case mav::LogRequestList::kId:   // log download: gcs_logs.cpp
    case mav::LogRequestData::kId:
    case mav::LogErase::kId:
    case mav::LogRequestEnd::kId:
      if (handle_log(f)) return;
      break;
    case mav::CommandInt::kId: {   // x, y as the integers they are (local frames: m x 1e4)
      mav::CommandInt m{};
      (void)mav::decode(f, m);
      if (!for_us(m.target_system, m.target_component)) break;
      on_command({m.command,
                  {m.param1, m.param2, m.param3, m.param4, static_cast<float>(m.x), static_cast<float>(m.y), m.z},
                  f.sysid, f.compid});
      return;
    }
    default:
      stats_.ignored.bump();
      return;
  }
  stats_.not_for_us.bump();
}

void Link::on_param_set(const mav::ParamSet& m) {
  const std::string_view name = param_name(m.param_id);
  char text[mav::kStatusTextLen + 1];
  const auto idx = store_.index_of(name);
  if (!idx) {
    stats_.unknown_params.bump();
    std::snprintf(text, sizeof text, "param set: no parameter '%.*s'", static_cast<int>(name.size()), name.data());
    status_text(mav::kSeverityWarning, text);
    return;
  }
  const params::ParamDef& d = store_.def(*idx);
  auto refuse = [&](const char* why) {
    stats_.param_sets_refused.bump();
    send_param(*idx);   // the value it keeps
    std::snprintf(text, sizeof text, "%s: %s", d.name, why);
    status_text(mav::kSeverityWarning, text);
  };
  if (guard_ != nullptr) {
    if (const char* why = guard_(guard_ctx_); why != nullptr) return refuse(why);
  }
  if (m.param_type != mav_param_type(d.type)) return refuse("wrong MAV_PARAM_TYPE");
  const float v = m.param_value;
  Status<params::Error> st;
  if (d.type == params::Type::kFloat) {
    st = store_.set_float(name, v);
  } else {
    if (!std::isfinite(v) || v != std::trunc(v) || v >= kInt32Limit || v < -kInt32Limit) {
      return refuse("value is not an integer");
    }
    const auto i = static_cast<int32_t>(v);
    switch (d.type) {
      case params::Type::kInt32: st = store_.set_int(name, i); break;
      case params::Type::kEnum: st = store_.set_enum(name, i); break;
      case params::Type::kBool:
        if (i != 0 && i != 1) return refuse("bool wants 0 or 1");
        st = store_.set_bool(name, i == 1);
        break;
      case params::Type::kFloat: break;
    }
  }
  if (!st) {
    char value[24];
    std::snprintf(value, sizeof value, "%g", static_cast<double>(v));
    char why[mav::kStatusTextLen + 1];
    store_.explain(st.error(), name, value, why);
    stats_.param_sets_refused.bump();
    send_param(*idx);
    status_text(mav::kSeverityWarning, why);
    return;
  }
  stats_.param_sets_accepted.bump();
  send_param(*idx);
}

}  // namespace canopy::gcs
