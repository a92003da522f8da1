//! A storage array larger than one binding (the replay ring of many environments), held as
//! several buffers of at most `max_storage_buffer_binding_size` each and bound as consecutive
//! bindings `<name>0`, `<name>1`, ... Element `i` lives in part `i / part_len` at index
//! `i % part_len`. The kernels reach it through accessor functions the host writes for the
//! number of parts ([`SplitLayout::declarations`], [`SplitLayout::accessor`]); with one part the
//! accessor is a plain index.

use super::kernel::{self, read_back, Binding};
use super::shader::{Const, Generated};
use super::{GpuContext, GpuError};

/// Where the elements of a split array live: `parts` parts of `part_len` elements (the last
/// may hold fewer).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SplitLayout {
    /// Elements in all.
    pub len: usize,
    pub part_len: usize,
    pub parts: usize,
}

/// How many elements of `elem_bytes` one part holds: as many as one storage binding (and one
/// buffer) allows, or fewer when `max_part_bytes` asks (tests exercise the split that way).
pub fn part_len(limits: &wgpu::Limits, elem_bytes: usize, max_part_bytes: Option<u64>) -> usize {
    let mut bytes = limits.max_storage_buffer_binding_size.min(limits.max_buffer_size);
    if let Some(m) = max_part_bytes {
        bytes = bytes.min(m);
    }
    (bytes / elem_bytes as u64).max(1) as usize
}

impl SplitLayout {
    /// `len` elements in parts of `part_len`.
    pub fn new(len: usize, part_len: usize) -> SplitLayout {
        SplitLayout { len, part_len, parts: len.div_ceil(part_len).max(1) }
    }

    /// Elements of part `k`.
    pub fn part_elems(&self, k: usize) -> usize {
        self.part_len.min(self.len.saturating_sub(k * self.part_len))
    }

    /// The WGSL constant `<upper name>_PART` = elements per part.
    pub fn part_const(&self, name: &str) -> Const {
        Const::u32(format!("{}_PART", name.to_uppercase()), self.part_len)
    }

    /// `@group(0) @binding(first + k) var<storage, ACCESS> <name>k: array<elem>;` for every part.
    pub fn declarations(&self, name: &str, elem: &str, access: Binding, first: u32) -> String {
        let access = match access {
            Binding::ReadWrite => "read_write",
            _ => "read",
        };
        (0..self.parts)
            .map(|k| format!("@group(0) @binding({}) var<storage, {access}> {name}{k}: array<{elem}>;\n", first + k as u32))
            .collect()
    }

    /// A function `signature` whose body is `body` with `{part}` replaced by the part's array
    /// and `{i}` by the element index within the part, for element `index` (a WGSL expression,
    /// usually a parameter of the signature). With several parts, a switch over the part.
    pub fn accessor(&self, name: &str, signature: &str, index: &str, body: &str) -> String {
        if self.parts == 1 {
            return format!("{signature} {{\n    {}\n}}\n", body.replace("{part}", &format!("{name}0")).replace("{i}", index));
        }
        let local = format!("({index} % {}_PART)", name.to_uppercase());
        let case = |k: usize| body.replace("{part}", &format!("{name}{k}")).replace("{i}", &local);
        let mut s = format!("{signature} {{\n    switch ({index} / {}_PART) {{\n", name.to_uppercase());
        for k in 0..self.parts - 1 {
            s.push_str(&format!("        case {k}u: {{ {} }}\n", case(k)));
        }
        s.push_str(&format!("        default: {{ {} }}\n    }}\n}}\n", case(self.parts - 1)));
        s
    }
}

/// The parts of one split array on the device.
pub struct SplitArray {
    pub label: &'static str,
    pub layout: SplitLayout,
    pub elem_bytes: usize,
    pub parts: Vec<wgpu::Buffer>,
}

impl SplitArray {
    /// A zeroed array of `len` elements of `elem_bytes`, split as [`part_len`] says. `others`:
    /// the storage bindings the kernels that bind it use besides its parts; the parts must fit
    /// into what the adapter allows per shader stage, else the error names the bytes needed.
    pub fn zeroed(
        ctx: &GpuContext,
        label: &'static str,
        len: usize,
        elem_bytes: usize,
        max_part_bytes: Option<u64>,
        others: u32,
    ) -> Result<SplitArray, GpuError> {
        let layout = SplitLayout::new(len, part_len(&ctx.limits, elem_bytes, max_part_bytes));
        let allowed = ctx.limits.max_storage_buffers_per_shader_stage.saturating_sub(others) as usize;
        if layout.parts > allowed {
            return Err(GpuError::Invalid(format!(
                "{label} needs {} bytes: {} storage bindings of at most {} bytes, but the adapter allows {} storage buffers per shader stage ({others} of them taken by the kernels' other buffers)",
                len as u64 * elem_bytes as u64,
                layout.parts,
                layout.part_len as u64 * elem_bytes as u64,
                ctx.limits.max_storage_buffers_per_shader_stage
            )));
        }
        let parts = (0..layout.parts)
            .map(|k| kernel::storage_zeroed(ctx, &format!("{label} part {k}"), (layout.part_elems(k).max(1) * elem_bytes) as u64))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(SplitArray { label, layout, elem_bytes, parts })
    }

    /// Bytes in all.
    pub fn bytes(&self) -> u64 {
        self.layout.len as u64 * self.elem_bytes as u64
    }

    /// The binding kinds of the parts (appended to a kernel's layout).
    pub fn bindings(&self, access: Binding) -> Vec<Binding> {
        vec![access; self.parts.len()]
    }

    /// Declarations and accessors as one generated piece of a kernel's source.
    pub fn generated(name: &'static str, pieces: &[String]) -> Generated {
        Generated { name, text: pieces.concat() }
    }

    /// Every element, parts concatenated (tests and log intervals only).
    pub fn read_all<T: bytemuck::Pod>(&self, ctx: &GpuContext) -> Result<Vec<T>, GpuError> {
        assert_eq!(std::mem::size_of::<T>(), self.elem_bytes, "{}: element size", self.label);
        let mut out = Vec::with_capacity(self.layout.len);
        for (k, part) in self.parts.iter().enumerate() {
            out.extend(read_back::<T>(ctx, part, self.layout.part_elems(k))?);
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn part_len_follows_the_binding_limit_and_the_override() {
        let l = wgpu::Limits { max_storage_buffer_binding_size: 1000, max_buffer_size: 5000, ..Default::default() };
        assert_eq!(part_len(&l, 112, None), 8);
        assert_eq!(part_len(&l, 112, Some(300)), 2);
        assert_eq!(part_len(&l, 112, Some(10)), 1);
    }

    #[test]
    fn layout_counts_parts_and_their_elements() {
        let s = SplitLayout::new(10, 4);
        assert_eq!((s.parts, s.part_elems(0), s.part_elems(1), s.part_elems(2)), (3, 4, 4, 2));
        assert_eq!(SplitLayout::new(8, 8).parts, 1);
    }

    #[test]
    fn accessors_index_one_part_directly_and_switch_over_several() {
        let one = SplitLayout::new(8, 8).accessor("ring", "fn get(i: u32) -> u32", "i", "return {part}[{i}];");
        assert_eq!(one, "fn get(i: u32) -> u32 {\n    return ring0[i];\n}\n");
        let three = SplitLayout::new(10, 4).accessor("ring", "fn get(i: u32) -> u32", "i", "return {part}[{i}];");
        assert!(three.contains("switch (i / RING_PART)"), "{three}");
        assert!(three.contains("case 0u: { return ring0[(i % RING_PART)]; }"), "{three}");
        assert!(three.contains("case 1u: { return ring1[(i % RING_PART)]; }"), "{three}");
        assert!(three.contains("default: { return ring2[(i % RING_PART)]; }"), "{three}");
        let d = SplitLayout::new(10, 4).declarations("ring", "u32", Binding::ReadOnly, 5);
        assert_eq!(d.lines().count(), 3);
        assert!(d.contains("@group(0) @binding(7) var<storage, read> ring2: array<u32>;"), "{d}");
    }
}
