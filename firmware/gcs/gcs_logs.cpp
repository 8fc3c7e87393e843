// gcs: log download, PX4's way: LOG_REQUEST_LIST -> one LOG_ENTRY per log (paced by update()),
// LOG_REQUEST_DATA -> LOG_DATA chunks of 90 bytes from the asked offset (paced likewise; a new
// request replaces the running one), LOG_REQUEST_END, LOG_ERASE. See gcs.hpp.
#include <cstdio>

#include "firmware/gcs/gcs.hpp"

namespace canopy::gcs {
namespace {

namespace mav = canopy::mavlink;

constexpr uint16_t kLastLogAll = 0xFFFF;   // LOG_REQUEST_LIST.end: the last log there is

}  // namespace

bool Link::handle_log(const mav::Frame& f) {
  switch (f.msgid) {
    case mav::LogRequestList::kId: {
      mav::LogRequestList m{};
      (void)mav::decode(f, m);
      if (!for_us(m.target_system, m.target_component)) return false;
      const uint16_t n = logs_ != nullptr ? logs_->refresh() : 0;
      if (logs_ == nullptr) stats_.unsupported.bump();
      if (n == 0) {   // the protocol's "no logs": one entry with num_logs 0
        send(mav::LogEntry{});
        stats_.log_entries_sent.bump();
        log_.listing = false;
        return true;
      }
      const uint16_t last = m.end == kLastLogAll || m.end >= n ? static_cast<uint16_t>(n - 1) : m.end;
      if (m.start > last) {
        char text[mav::kStatusTextLen + 1];
        std::snprintf(text, sizeof text, "log list: no logs in %u..%u (%u logs)", unsigned{m.start},
                      unsigned{m.end}, unsigned{n});
        status_text(mav::kSeverityWarning, text);
        stats_.log_refused.bump();
        log_.listing = false;
        return true;
      }
      log_.listing = true;
      log_.list_next = m.start;
      log_.list_last = last;
      return true;
    }
    case mav::LogRequestData::kId: {
      mav::LogRequestData m{};
      (void)mav::decode(f, m);
      if (!for_us(m.target_system, m.target_component)) return false;
      on_log_data_request(m);
      return true;
    }
    case mav::LogErase::kId: {
      mav::LogErase m{};
      (void)mav::decode(f, m);
      if (!for_us(m.target_system, m.target_component)) return false;
      on_log_erase();
      return true;
    }
    case mav::LogRequestEnd::kId: {
      mav::LogRequestEnd m{};
      (void)mav::decode(f, m);
      if (!for_us(m.target_system, m.target_component)) return false;
      log_.sending = false;
      if (logs_ != nullptr) logs_->end();
      return true;
    }
    default: return false;
  }
}

void Link::on_log_data_request(const mav::LogRequestData& m) {
  log_.sending = false;
  LogStore::Entry e{};
  if (logs_ == nullptr || !logs_->entry(m.id, e)) {
    // No such log: said by name, and answered with the protocol's end-of-data (count 0) so a
    // client waiting for the offset stops there.
    char text[mav::kStatusTextLen + 1];
    std::snprintf(text, sizeof text, "log data: no log id %u (%u logs)", unsigned{m.id},
                  unsigned{logs_ != nullptr ? logs_->count() : uint16_t{0}});
    status_text(mav::kSeverityWarning, text);
    stats_.log_refused.bump();
    mav::LogData d{};
    d.id = m.id;
    d.ofs = m.ofs;
    send(d);
    return;
  }
  if (m.ofs >= e.size) {   // at or past the end: count 0 ("end of log")
    if (m.ofs > e.size) stats_.log_refused.bump();
    mav::LogData d{};
    d.id = m.id;
    d.ofs = m.ofs;
    send(d);
    return;
  }
  const uint64_t want = static_cast<uint64_t>(m.ofs) + m.count;
  log_.sending = m.count > 0;
  log_.id = m.id;
  log_.ofs = m.ofs;
  log_.end = want >= e.size ? e.size : static_cast<uint32_t>(want);
}

void Link::on_log_erase() {
  const char* why = logs_ == nullptr ? "no log storage" : nullptr;
  if (why == nullptr && guard_ != nullptr) why = guard_(guard_ctx_);
  if (why == nullptr) why = logs_->erase_all();
  log_.listing = false;
  log_.sending = false;
  char text[mav::kStatusTextLen + 1];
  if (why != nullptr) {
    std::snprintf(text, sizeof text, "log erase refused: %s", why);
    stats_.log_refused.bump();
    status_text(mav::kSeverityWarning, text);
    return;
  }
  status_text(mav::kSeverityInfo, "log erase: all logs erased");
}

void Link::pump_logs() {
  if (logs_ == nullptr) return;
  // Never the last kStreamsPerUpdate queue slots: replies to the ground station go first.
  auto room = [this] { return count_ + kStreamsPerUpdate < queue_.size(); };
  for (std::size_t k = 0; k < kLogEntriesPerUpdate && log_.listing && room(); ++k) {
    LogStore::Entry e{};
    const uint16_t id = log_.list_next;
    if (logs_->entry(id, e)) {
      mav::LogEntry le{};
      le.id = id;
      le.num_logs = logs_->count();
      le.last_log_num = static_cast<uint16_t>(le.num_logs - 1);
      le.time_utc = e.time_utc;
      le.size = e.size;
      send(le);
      stats_.log_entries_sent.bump();
    }
    if (id >= log_.list_last) log_.listing = false;
    ++log_.list_next;
  }
  for (std::size_t k = 0; k < kLogDataPerUpdate && log_.sending && room(); ++k) {
    mav::LogData d{};
    d.id = log_.id;
    d.ofs = log_.ofs;
    const uint32_t left = log_.end - log_.ofs;
    const std::size_t chunk = left < mav::kLogDataLen ? left : mav::kLogDataLen;
    const int32_t n = logs_->read(log_.id, log_.ofs, std::span<uint8_t>(d.data, chunk));
    if (n <= 0) {   // the file shrank or the read failed: say where, stop the transfer
      char text[mav::kStatusTextLen + 1];
      std::snprintf(text, sizeof text, "log data: read of log %u failed at %lu", unsigned{log_.id},
                    static_cast<unsigned long>(log_.ofs));
      status_text(mav::kSeverityError, text);
      stats_.log_refused.bump();
      log_.sending = false;
      break;
    }
    d.count = static_cast<uint8_t>(n);
    send(d);
    stats_.log_data_sent.bump();
    log_.ofs += static_cast<uint32_t>(n);
    if (log_.ofs >= log_.end) log_.sending = false;
  }
}

}  // namespace canopy::gcs
