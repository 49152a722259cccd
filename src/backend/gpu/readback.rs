//! Getting results back from the GPU: waiting for the queue, copying buffers into a mappable
//! one and reading it, and the timestamp queries that time each phase of a step.

use std::cell::Cell;

use super::GpuError;
use super::context::GpuContext;
use crate::step::Transfers;

/// A simulator's count of what crosses between the host and the device ([`Transfers`]).
#[derive(Debug, Default)]
pub(crate) struct Traffic(Cell<Transfers>);

impl Traffic {
    /// The counts so far.
    pub(crate) fn get(&self) -> Transfers {
        self.0.get()
    }

    fn add(&self, f: impl FnOnce(&mut Transfers)) {
        let mut t = self.0.get();
        f(&mut t);
        self.0.set(t);
    }

    /// Counts a submission.
    pub(crate) fn submitted(&self) {
        self.add(|t| t.submissions += 1);
    }

    /// Counts `bytes` written to the device.
    pub(crate) fn uploaded(&self, bytes: usize) {
        self.add(|t| t.bytes_up += bytes as u64);
    }

    /// A whole-buffer write through `queue`, counted here (for code that holds the simulator's
    /// parts apart and cannot call its `upload`).
    pub(crate) fn writer<'a>(&'a self, queue: &'a wgpu::Queue) -> impl Fn(&wgpu::Buffer, &[u8]) + 'a {
        move |buffer, data| {
            self.uploaded(data.len());
            queue.write_buffer(buffer, 0, data);
        }
    }
}

/// Timestamp queries: begin and end of the element, assembly, boundary, solve and finish
/// phases (indices 0..10), and of the boundary phase's preconditioner application (10, 11).
pub(crate) struct Timer {
    pub(crate) set: wgpu::QuerySet,
    pub(crate) resolve: wgpu::Buffer,
    pub(crate) period_ns: f64,
}

/// Timestamps per step: a begin and an end for each of five phases and for one application of
/// the preconditioner.
pub(crate) const TIMESTAMPS: u32 = 12;

impl Timer {
    /// The timer, when the device has timestamp queries.
    pub(crate) fn new(ctx: &GpuContext) -> Option<Self> {
        let dev = &ctx.device;
        dev.features().contains(wgpu::Features::TIMESTAMP_QUERY).then(|| Timer {
            set: dev.create_query_set(&wgpu::QuerySetDescriptor {
                label: Some("phases"),
                ty: wgpu::QueryType::Timestamp,
                count: TIMESTAMPS,
            }),
            resolve: dev.create_buffer(&wgpu::BufferDescriptor {
                label: Some("timestamps"),
                size: 8 * TIMESTAMPS as u64,
                usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            }),
            period_ns: ctx.queue.get_timestamp_period() as f64,
        })
    }
}

/// Waits until the device has finished all the work submitted to its queue (counted).
pub(crate) fn wait(device: &wgpu::Device, traffic: &Traffic) -> Result<(), GpuError> {
    traffic.add(|t| t.host_waits += 1);
    device.poll(wgpu::PollType::wait_indefinitely()).map(|_| ()).map_err(|e| GpuError::Readback(e.to_string()))
}

thread_local! {
    /// Staging buffers [`read_ranges`] has created on this thread (the step's read-backs fit
    /// the read-back buffer, so a step never adds one; tests check that).
    static STAGING_CREATED: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
}

/// How many staging buffers the read-backs of this thread have created so far (diagnostic
/// downloads such as element records and matrices do; a step must not).
pub fn staging_buffers_created() -> usize {
    STAGING_CREATED.with(std::cell::Cell::get)
}

/// Copies `len` bytes of each (buffer, length) source into `readback` (or a staging buffer of
/// its own when they do not fit), maps it and returns the bytes. Sources sit at 4-byte offsets
/// and a `Vec<u8>` promises no alignment, so callers decode with `pod_collect_to_vec` /
/// `pod_read_unaligned`, never `cast_slice` (an 8-byte timestamp at a 4-mod-8 offset panicked in
/// the editor's contact scene).
pub(crate) fn read(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    traffic: &Traffic,
    readback: &wgpu::Buffer,
    sources: &[(&wgpu::Buffer, u64)],
) -> Result<Vec<u8>, GpuError> {
    read_ranges(device, queue, traffic, readback, sources.iter().map(|&(b, len)| (b, 0, len)))
}

/// As [`read`], for (buffer, byte offset, length) ranges.
pub(crate) fn read_ranges<'a>(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    traffic: &Traffic,
    readback: &wgpu::Buffer,
    sources: impl Iterator<Item = (&'a wgpu::Buffer, u64, u64)> + Clone,
) -> Result<Vec<u8>, GpuError> {
    let total: u64 = sources.clone().map(|(_, _, len)| len.next_multiple_of(4)).sum();
    // The step's read-backs fit the buffer made for them; the diagnostic downloads
    // (positions, element data, matrix) get a staging buffer of their own.
    let staging;
    let target = if total <= readback.size() {
        readback
    } else {
        STAGING_CREATED.with(|c| c.set(c.get() + 1));
        staging = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("staging"),
            size: total.next_multiple_of(16),
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        &staging
    };
    let mut enc = device.create_command_encoder(&Default::default());
    let mut offset = 0;
    for (buf, from, len) in sources {
        if len > 0 {
            enc.copy_buffer_to_buffer(buf, from, target, offset, len);
        }
        offset += len.next_multiple_of(4);
    }
    queue.submit([enc.finish()]);
    traffic.submitted();
    traffic.add(|t| t.bytes_down += offset);
    let slice = target.slice(..offset.max(4));
    slice.map_async(wgpu::MapMode::Read, |_| {});
    wait(device, traffic)?;
    let data = slice.get_mapped_range().map_err(|e| GpuError::Readback(e.to_string()))?.to_vec();
    target.unmap();
    Ok(data)
}
