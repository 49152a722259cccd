//! The wgpu device and queue the GPU backend runs on.

use super::GpuError;

/// A wgpu device and queue with a description of the adapter (cloning shares them).
#[derive(Clone)]
pub struct GpuContext {
    /// Device.
    pub device: wgpu::Device,
    /// Queue.
    pub queue: wgpu::Queue,
    /// Adapter description (name, backend, device type).
    pub info: wgpu::AdapterInfo,
}

impl GpuContext {
    /// Opens the default adapter (high performance) with its own limits.
    pub fn new() -> Result<Self, GpuError> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::HighPerformance,
            ..Default::default()
        }))
        .map_err(|e| GpuError::NoAdapter(e.to_string()))?;
        let info = adapter.get_info();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("fissure"),
            // Timestamp queries give per-phase GPU times where the adapter has them.
            required_features: adapter.features() & wgpu::Features::TIMESTAMP_QUERY,
            required_limits: adapter.limits(),
            ..Default::default()
        }))
        .map_err(|e| GpuError::Device(e.to_string()))?;
        Ok(Self { device, queue, info })
    }

    /// Wraps a device someone else opened (the editor's renderer), so the simulator's buffers
    /// can be drawn directly. The device needs the adapter's limits (the kernels bind more
    /// storage buffers than wgpu's defaults allow); timestamps are used when it has them.
    pub fn from_device(device: wgpu::Device, queue: wgpu::Queue, info: wgpu::AdapterInfo) -> Self {
        Self { device, queue, info }
    }

    /// One line naming the adapter: "llvmpipe (Vulkan, Cpu)".
    pub fn describe(&self) -> String {
        format!("{} ({:?}, {:?})", self.info.name, self.info.backend, self.info.device_type)
    }
}

/// Runs `make` (buffers, pipelines, bind groups) with wgpu's out-of-memory and validation
/// errors caught: such an error comes back as [`GpuError::Creation`]
/// instead of reaching wgpu's default handler (which panics).
pub(crate) fn created<T>(dev: &wgpu::Device, make: impl FnOnce() -> T) -> Result<T, GpuError> {
    let oom = dev.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
    let validation = dev.push_error_scope(wgpu::ErrorFilter::Validation);
    let made = make();
    let invalid = pollster::block_on(validation.pop());
    match invalid.or(pollster::block_on(oom.pop())) {
        Some(e) => Err(GpuError::Creation(e.to_string())),
        None => Ok(made),
    }
}
