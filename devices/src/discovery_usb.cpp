// USB enumeration and hot-plug through libusb.
//
// libusb forbids most I/O inside a hot-plug callback, so the callback only records the device
// (with a reference held) and the watcher thread reads the string descriptors and calls the
// user's callback after libusb_handle_events returns.

#include <moldcell/devices/discovery.hpp>

#include <atomic>
#include <deque>
#include <map>
#include <mutex>
#include <thread>

#include <fmt/format.h>
#include <libusb.h>

namespace moldcell::devices {
namespace {

using core::ErrorCode;
using core::fail;

core::Error usb_error(const char* what, int rc) {
  const ErrorCode code = (rc == LIBUSB_ERROR_NOT_SUPPORTED || rc == LIBUSB_ERROR_ACCESS ||
                          rc == LIBUSB_ERROR_NO_DEVICE || rc == LIBUSB_ERROR_OTHER)
                             ? ErrorCode::Unsupported
                             : ErrorCode::Device;
  return core::Error{code, fmt::format("{}: {}", what, libusb_strerror(static_cast<libusb_error>(rc)))};
}

core::Result<libusb_context*> open_context() {
  libusb_context* ctx = nullptr;
  const int rc = libusb_init(&ctx);
  if (rc != LIBUSB_SUCCESS) return tl::unexpected(usb_error("cannot use USB here (libusb_init)", rc));
  return ctx;
}

// Identity from the device descriptor; strings too when the device can be opened (often it cannot
// without udev rules, which is fine: VID:PID is what the boards table needs).
UsbIdentity identify(libusb_device* dev, bool read_strings) {
  UsbIdentity id;
  id.bus = libusb_get_bus_number(dev);
  id.address = libusb_get_device_address(dev);
  libusb_device_descriptor desc{};
  if (libusb_get_device_descriptor(dev, &desc) != LIBUSB_SUCCESS) return id;
  id.vid = desc.idVendor;
  id.pid = desc.idProduct;
  if (!read_strings) return id;
  libusb_device_handle* handle = nullptr;
  if (libusb_open(dev, &handle) != LIBUSB_SUCCESS) return id;
  auto read = [&](std::uint8_t index) {
    if (index == 0) return std::string();
    unsigned char buf[256];
    const int n = libusb_get_string_descriptor_ascii(handle, index, buf, sizeof buf);
    return n > 0 ? std::string(reinterpret_cast<const char*>(buf), static_cast<std::size_t>(n))
                 : std::string();
  };
  id.manufacturer = read(desc.iManufacturer);
  id.product = read(desc.iProduct);
  id.serial_number = read(desc.iSerialNumber);
  libusb_close(handle);
  return id;
}

}  // namespace

core::Result<std::vector<UsbIdentity>> list_usb_devices() {
  auto ctx = open_context();
  if (!ctx) return tl::unexpected(ctx.error());
  libusb_device** list = nullptr;
  const ssize_t n = libusb_get_device_list(*ctx, &list);
  if (n < 0) {
    auto e = usb_error("cannot list USB devices", static_cast<int>(n));
    libusb_exit(*ctx);
    return tl::unexpected(e);
  }
  std::vector<UsbIdentity> out;
  for (ssize_t i = 0; i < n; ++i) out.push_back(identify(list[i], true));
  libusb_free_device_list(list, 1);
  libusb_exit(*ctx);
  return out;
}

struct UsbHotplugWatcher::Impl {
  struct Pending {
    libusb_device* device;  // referenced
    bool arrived;
  };

  libusb_context* ctx = nullptr;
  libusb_hotplug_callback_handle handle = 0;
  bool registered = false;
  Callback on_event;
  std::atomic<bool> stop{false};
  std::thread thread;
  std::mutex mutex;
  std::deque<Pending> pending;                     // guarded by mutex
  std::map<libusb_device*, UsbIdentity> attached;  // watcher thread only; holds a reference each

  static int LIBUSB_CALL on_hotplug(libusb_context*, libusb_device* dev, libusb_hotplug_event event,
                                    void* self) {
    auto* impl = static_cast<Impl*>(self);
    std::lock_guard lock(impl->mutex);
    impl->pending.push_back({libusb_ref_device(dev), event == LIBUSB_HOTPLUG_EVENT_DEVICE_ARRIVED});
    return 0;  // stay registered
  }

  void drain() {
    std::deque<Pending> batch;
    {
      std::lock_guard lock(mutex);
      batch.swap(pending);
    }
    for (const auto& p : batch) {
      if (p.arrived) {
        // ENUMERATE may report a device twice (registration and the event thread): report it once.
        if (attached.count(p.device)) {
          libusb_unref_device(p.device);
          continue;
        }
        UsbIdentity id = identify(p.device, true);
        attached.emplace(p.device, id);
        on_event(UsbEvent{UsbEvent::Kind::Arrived, std::move(id)});
      } else {
        UsbEvent e{UsbEvent::Kind::Left, identify(p.device, false)};
        if (auto it = attached.find(p.device); it != attached.end()) {
          e.device = it->second;
          libusb_unref_device(it->first);
          attached.erase(it);
        }
        libusb_unref_device(p.device);
        on_event(e);
      }
    }
  }

  void run() {
    while (!stop.load()) {
      timeval tv{0, 200000};
      libusb_handle_events_timeout_completed(ctx, &tv, nullptr);
      drain();
    }
  }

  ~Impl() {
    stop.store(true);
    if (thread.joinable()) {
      libusb_interrupt_event_handler(ctx);
      thread.join();
    }
    if (registered) libusb_hotplug_deregister_callback(ctx, handle);
    for (const auto& p : pending) libusb_unref_device(p.device);
    for (const auto& [dev, _] : attached) libusb_unref_device(dev);
    if (ctx) libusb_exit(ctx);
  }
};

core::Result<std::unique_ptr<UsbHotplugWatcher>> UsbHotplugWatcher::start(Callback on_event,
                                                                          HotplugParams params) {
  if (!libusb_has_capability(LIBUSB_CAP_HAS_HOTPLUG))
    return fail(ErrorCode::Unsupported, "this libusb has no hot-plug support");
  if (params.vid < 0 || params.vid > 0xffff)
    return fail(ErrorCode::InvalidArgument, fmt::format("vendor id {} is outside [0, 0xffff]", params.vid));
  auto ctx = open_context();
  if (!ctx) return tl::unexpected(ctx.error());
  auto impl = std::make_unique<Impl>();
  impl->ctx = *ctx;
  impl->on_event = std::move(on_event);
  const int rc = libusb_hotplug_register_callback(
      impl->ctx,
      static_cast<libusb_hotplug_event>(LIBUSB_HOTPLUG_EVENT_DEVICE_ARRIVED |
                                        LIBUSB_HOTPLUG_EVENT_DEVICE_LEFT),
      params.report_present ? LIBUSB_HOTPLUG_ENUMERATE : LIBUSB_HOTPLUG_NO_FLAGS,
      params.vid == 0 ? LIBUSB_HOTPLUG_MATCH_ANY : params.vid, LIBUSB_HOTPLUG_MATCH_ANY,
      LIBUSB_HOTPLUG_MATCH_ANY, &Impl::on_hotplug, impl.get(), &impl->handle);
  if (rc != LIBUSB_SUCCESS) return tl::unexpected(usb_error("cannot watch USB hot-plug events", rc));
  impl->registered = true;
  Impl* raw = impl.get();
  impl->thread = std::thread([raw] { raw->run(); });
  return std::unique_ptr<UsbHotplugWatcher>(new UsbHotplugWatcher(std::move(impl)));
}

UsbHotplugWatcher::UsbHotplugWatcher(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
UsbHotplugWatcher::~UsbHotplugWatcher() = default;

}  // namespace moldcell::devices
