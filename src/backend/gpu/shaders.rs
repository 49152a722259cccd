//! The WGSL sources, embedded at build time. Each kernel file is compiled with
//! `shaders/common/common.wgsl` prepended (WGSL has no include).

/// Shared declarations (`Params`, `CgScalars`, helpers).
pub const COMMON: &str = include_str!("../../../shaders/common/common.wgsl");

/// The editor's viewport shader (`shaders/editor/view.wgsl`, standalone: no common prefix), in
/// tests only, so that the naga validation below covers it.
#[cfg(test)]
const EDITOR_VIEW: &str = include_str!("../../../shaders/editor/view.wgsl");

/// Kernel files: (name, source without the common prefix).
pub const KERNELS: [(&str, &str); 10] = [
    ("element", include_str!("../../../shaders/element.wgsl")),
    ("assemble", include_str!("../../../shaders/assemble.wgsl")),
    ("rhs", include_str!("../../../shaders/rhs.wgsl")),
    ("cg", include_str!("../../../shaders/cg.wgsl")),
    ("step", include_str!("../../../shaders/step.wgsl")),
    ("fracture", include_str!("../../../shaders/fracture.wgsl")),
    ("slide", include_str!("../../../shaders/slide.wgsl")),
    ("contact", include_str!("../../../shaders/contact.wgsl")),
    ("multigrid", include_str!("../../../shaders/multigrid.wgsl")),
    ("mg_slide", include_str!("../../../shaders/mg_slide.wgsl")),
];

/// The full source of kernel file `name` (common prefix included).
pub fn source(name: &str) -> String {
    let body =
        KERNELS.iter().find(|(n, _)| *n == name).map(|(_, s)| *s).unwrap_or_else(|| panic!("no shader named {name}"));
    format!("{COMMON}\n{body}")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn validate(name: &str, src: &str) {
        let module =
            naga::front::wgsl::parse_str(src).unwrap_or_else(|e| panic!("{name}.wgsl: {}", e.emit_to_string(src)));
        naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::all())
            .validate(&module)
            .unwrap_or_else(|e| panic!("{name}.wgsl: {e:?}"));
    }

    #[test]
    fn every_shader_validates_through_naga() {
        for (name, _) in KERNELS {
            validate(name, &source(name));
        }
        validate("editor/view", EDITOR_VIEW);
    }
}
