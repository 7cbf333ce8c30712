#include <moldcell/core/log.hpp>

#include <mutex>

#include <spdlog/sinks/dist_sink.h>

namespace moldcell::core {
namespace {

// Every module logger writes into this one distributing sink; the application fills it.
struct Registry {
  std::mutex mutex;
  std::shared_ptr<spdlog::sinks::dist_sink_mt> sink = std::make_shared<spdlog::sinks::dist_sink_mt>();
  spdlog::level::level_enum level = spdlog::level::warn;
};

Registry& registry() {
  static Registry r;
  return r;
}

}  // namespace

std::shared_ptr<spdlog::logger> logger(const std::string& module) {
  auto& r = registry();
  std::lock_guard lock(r.mutex);
  const std::string name = "moldcell." + module;
  if (auto existing = spdlog::get(name)) return existing;
  auto l = std::make_shared<spdlog::logger>(name, r.sink);
  l->set_level(r.level);
  spdlog::register_logger(l);
  return l;
}

void set_log_sink(spdlog::sink_ptr sink, spdlog::level::level_enum level) {
  auto& r = registry();
  std::lock_guard lock(r.mutex);
  r.sink->set_sinks({std::move(sink)});
  r.level = level;
  spdlog::apply_all([level](const std::shared_ptr<spdlog::logger>& l) { l->set_level(level); });
}

}  // namespace moldcell::core
