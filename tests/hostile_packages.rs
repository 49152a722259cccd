//! Packages damaged past what the checksums see: a manifest edited by hand or by a tool with a
//! bug, arrays whose checksums were recomputed after the damage. Each case is re-sealed (every
//! CRC made right again) so that it reaches the checks of meaning, and each must be refused with
//! a message that names the file and the part; an unsealed bit flip anywhere in the manifest
//! must be refused by the manifest's own CRC. The good package re-sealed unchanged must load, so
//! the re-sealing is not what the refusals see.

use fissure::package;
use fissure::scenes;
use serde_json::{Value, json};

/// A package taken apart: the manifest as JSON and each array's bytes, by manifest order.
struct Parts {
    manifest: Value,
    arrays: Vec<Vec<u8>>,
}

impl Parts {
    fn of(bytes: &[u8]) -> Parts {
        let len = u64::from_le_bytes(bytes[16..24].try_into().expect("8")) as usize;
        let manifest: Value = serde_json::from_slice(&bytes[24..24 + len]).expect("manifest");
        let arrays = manifest["arrays"]
            .as_array()
            .expect("arrays")
            .iter()
            .map(|a| {
                let (o, b) =
                    (a["offset"].as_u64().expect("offset") as usize, a["bytes"].as_u64().expect("bytes") as usize);
                bytes[o..o + b].to_vec()
            })
            .collect();
        Parts { manifest, arrays }
    }

    fn index(&self, name: &str) -> usize {
        self.manifest["arrays"].as_array().expect("arrays").iter().position(|a| a["name"] == name).expect("array")
    }

    fn u32s(&mut self, name: &str) -> Vec<u32> {
        let i = self.index(name);
        self.arrays[i].chunks_exact(4).map(|c| u32::from_le_bytes(c.try_into().expect("4"))).collect()
    }

    fn set_u32s(&mut self, name: &str, v: &[u32]) {
        let i = self.index(name);
        self.arrays[i] = v.iter().flat_map(|x| x.to_le_bytes()).collect();
    }

    /// Takes array `name` out of the table and the data (a package of an older schema).
    fn drop_array(&mut self, name: &str) {
        let i = self.index(name);
        self.manifest["arrays"].as_array_mut().expect("arrays").remove(i);
        self.arrays.remove(i);
    }

    fn f64s(&mut self, name: &str) -> Vec<f64> {
        let i = self.index(name);
        self.arrays[i].chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().expect("8"))).collect()
    }

    fn set_f64s(&mut self, name: &str, v: &[f64]) {
        let i = self.index(name);
        self.arrays[i] = v.iter().flat_map(|x| x.to_le_bytes()).collect();
    }

    /// The package with every offset, length and CRC made consistent with the parts (the
    /// entries' `offset` is kept where `keep_offsets` names the array: a deliberate overlap).
    fn seal(&self, keep_offsets: &[&str]) -> Vec<u8> {
        let mut m = self.manifest.clone();
        let mut blob = Vec::new();
        let entries = m["arrays"].as_array_mut().expect("arrays");
        let mut rel = Vec::new();
        for (e, data) in entries.iter_mut().zip(&self.arrays) {
            while blob.len() % 8 != 0 {
                blob.push(0);
            }
            rel.push(blob.len() as u64);
            e["bytes"] = json!(data.len());
            e["crc32"] = json!(crc32fast::hash(data));
            blob.extend_from_slice(data);
        }
        // The offsets' digits change the manifest's length: iterate to a fixed point.
        let mut start = 0u64;
        for _ in 0..8 {
            for (k, e) in m["arrays"].as_array_mut().expect("arrays").iter_mut().enumerate() {
                if !keep_offsets.iter().any(|n| e["name"] == *n) {
                    e["offset"] = json!(start + rel[k]);
                }
            }
            let len = serde_json::to_vec(&m).expect("json").len() as u64;
            let s = (24 + len).next_multiple_of(8);
            if s == start {
                break;
            }
            start = s;
        }
        let json = serde_json::to_vec(&m).expect("json");
        let mut out = Vec::new();
        out.extend_from_slice(package::MAGIC);
        out.extend_from_slice(&package::SCHEMA_VERSION.to_le_bytes());
        out.extend_from_slice(&crc32fast::hash(&json).to_le_bytes());
        out.extend_from_slice(&(json.len() as u64).to_le_bytes());
        out.extend_from_slice(&json);
        out.resize(start as usize, 0);
        out.extend_from_slice(&blob);
        out
    }
}

fn good() -> Vec<u8> {
    package::to_bytes(&scenes::built_in("blunt-dissection", 1.0).expect("known").expect("builds"))
}

/// Why a case was not refused as it should be (`None`: refused with `expect` in the message,
/// which names the file).
fn not_refused(what: &str, bytes: &[u8], expect: &str) -> Option<String> {
    let r = std::panic::catch_unwind(|| package::from_bytes(bytes, "case.fsp"));
    let Ok(r) = r else { return Some(format!("{what}: panicked")) };
    let Err(e) = r else { return Some(format!("{what}: accepted")) };
    let msg = e.to_string();
    println!("{what}: {msg}");
    (!(msg.starts_with("case.fsp") && msg.contains(expect))).then(|| format!("{what}: expected '{expect}' in: {msg}"))
}

fn refused(what: &str, bytes: &[u8], expect: &str) {
    if let Some(why) = not_refused(what, bytes, expect) {
        panic!("{why}");
    }
}

/// Every case refused; the failures all listed (with their count), not only the first.
fn all_refused(cases: &[(String, Vec<u8>, &str)]) {
    let failed: Vec<String> = cases.iter().filter_map(|(w, b, e)| not_refused(w, b, e)).collect();
    assert!(failed.is_empty(), "{} of {} cases not refused:\n{}", failed.len(), cases.len(), failed.join("\n"));
}

#[test]
fn resealing_an_unchanged_package_keeps_it_valid() {
    let good = good();
    let sealed = Parts::of(&good).seal(&[]);
    let a = package::from_bytes(&good, "good").expect("good loads");
    let b = package::from_bytes(&sealed, "sealed").expect("resealed loads");
    assert_eq!(a.model.mesh, b.model.mesh);
    assert_eq!(a.instruments, b.instruments);
}

#[test]
fn every_bit_flip_in_the_manifest_or_its_checksum_is_refused() {
    let good = good();
    let len = u64::from_le_bytes(good[16..24].try_into().expect("8")) as usize;
    let mut refused_by_crc = 0;
    for byte in (12..16).chain(24..24 + len) {
        for bit in 0..8 {
            let mut b = good.clone();
            b[byte] ^= 1 << bit;
            let msg = package::from_bytes(&b, "case.fsp")
                .err()
                .unwrap_or_else(|| panic!("flip of bit {bit} of byte {byte} accepted"))
                .to_string();
            assert!(msg.starts_with("case.fsp"), "{msg}");
            refused_by_crc += usize::from(msg.contains("manifest is corrupt"));
        }
    }
    assert_eq!(refused_by_crc, 8 * (len + 4), "every flip is caught by the manifest's CRC");
}

#[test]
fn schema_1_packages_still_read_and_a_schema_1_header_must_be_clean() {
    let good = good();
    // A package as schema 1 wrote it: no boundary arrays, no manifest checksum.
    let mut p = Parts::of(&good);
    assert_eq!(p.manifest["schema"], json!(package::SCHEMA_VERSION));
    p.manifest["schema"] = json!(1);
    p.drop_array("boundary.triangles");
    p.drop_array("boundary.region");
    let mut old = p.seal(&[]);
    old[8..12].copy_from_slice(&1u32.to_le_bytes());
    old[12..16].copy_from_slice(&0u32.to_le_bytes());
    let a = package::from_bytes(&old, "old.fsp").expect("schema 1 reads");
    assert_eq!(a.model.mesh, package::from_bytes(&good, "good").expect("good").model.mesh);
    let mut dirty = old.clone();
    dirty[13] = 7;
    refused("schema 1 with bytes in its reserved field", &dirty, "schema 1 has 0 there");
}

/// Schema 4's boundary triangles: checked against the elements (winding, order, region), and
/// present exactly from schema 4 on.
#[test]
fn boundary_triangles_are_checked_against_the_elements() {
    let good = good();
    let mut p = Parts::of(&good);
    let tris = p.u32s("boundary.triangles");
    assert_eq!(tris.len() % 3, 0);
    let mut flipped = tris.clone();
    flipped.swap(3 * 7 + 1, 3 * 7 + 2);
    p.set_u32s("boundary.triangles", &flipped);
    refused("a triangle wound inwards", &p.seal(&[]), "boundary.triangles");
    let mut p = Parts::of(&good);
    package::from_bytes(&p.seal(&[]), "resealed").expect("the parts sealed again, unchanged, read");
    let mut region = p.u32s("boundary.region");
    region[3] += 1;
    p.set_u32s("boundary.region", &region);
    refused("a triangle of the wrong region", &p.seal(&[]), "boundary.region");
    let mut p = Parts::of(&good);
    p.drop_array("boundary.region");
    refused("schema 4 without the boundary regions", &p.seal(&[]), "boundary.region");
    let mut p = Parts::of(&good);
    let short = p.u32s("boundary.triangles")[3..].to_vec();
    p.set_u32s("boundary.triangles", &short);
    refused("one triangle short", &p.seal(&[]), "boundary.triangles");
    // Schema 3 had no boundary arrays: one there is an unknown array.
    let mut p = Parts::of(&good);
    p.manifest["schema"] = json!(3);
    let mut three = p.seal(&[]);
    three[8..12].copy_from_slice(&3u32.to_le_bytes());
    refused("schema 3 with boundary arrays", &three, "not an array this package has");
}

/// Schema 5's solver field `amg_refresh_lag`: written only when it is not the default (so that
/// the default reads as schema 4 wrote it), read back, and refused in an older schema.
#[test]
fn the_refresh_lag_is_written_when_set_and_refused_before_schema_5() {
    let good = good();
    let p = Parts::of(&good);
    assert!(p.manifest["solver"].get("amg_refresh_lag").is_none(), "the default is not written");
    let lagged = edited(&good, |m| m["solver"]["amg_refresh_lag"] = json!(5));
    let read = package::from_bytes(&lagged, "lagged.fsp").expect("schema 5 with a lag");
    assert_eq!(read.settings.amg_refresh_lag, 5);
    let mut p = Parts::of(&lagged);
    p.manifest["schema"] = json!(4);
    let mut four = p.seal(&[]);
    four[8..12].copy_from_slice(&4u32.to_le_bytes());
    refused("schema 4 with a refresh lag", &four, "schema 4 does not have");
    let mut p = Parts::of(&good);
    p.manifest["schema"] = json!(4);
    let mut four = p.seal(&[]);
    four[8..12].copy_from_slice(&4u32.to_le_bytes());
    package::from_bytes(&four, "four.fsp").expect("schema 4 without it reads");
}

/// One manifest edit, re-sealed.
fn edited(good: &[u8], edit: impl FnOnce(&mut Value)) -> Vec<u8> {
    let mut p = Parts::of(good);
    edit(&mut p.manifest);
    p.seal(&[])
}

#[test]
fn manifest_edits_are_refused_naming_the_field() {
    let good = good();
    let m = Parts::of(&good).manifest;
    assert!(m["instruments"].as_array().expect("instruments").len() >= 2, "the scene has two spatulas");
    let rename = |v: &mut Value, from: &str, to: &str| {
        let o = v.as_object_mut().expect("object");
        let x = o.remove(from).unwrap_or_else(|| panic!("{from}"));
        o.insert(to.into(), x);
    };
    let edits: Vec<(&str, Vec<u8>, &str)> = vec![
        ("unknown top-level field", edited(&good, |m| m["colour"] = json!("red")), "colour"),
        (
            "renamed fracture threshold",
            edited(&good, |m| rename(&mut m["materials"][0], "fracture_threshold_pa", "fracture_threshold_pz")),
            "fracture_threshold_pz",
        ),
        (
            "misspelt gravity",
            edited(&good, |m| m["solver"]["gravity_m_per_s"] = json!([0.0, 0.0, -9.81])),
            "gravity_m_per_s",
        ),
        ("unknown instrument field", edited(&good, |m| m["instruments"][0]["sharp"] = json!(true)), "sharp"),
        ("unknown stage", edited(&good, |m| m["stages"]["melting"] = json!(true)), "melting"),
        ("unknown group field", edited(&good, |m| m["groups"][0]["group"]["glue"] = json!(1)), "glue"),
        ("unknown array field", edited(&good, |m| m["arrays"][0]["endian"] = json!("big")), "endian"),
        ("negative time step", edited(&good, |m| m["solver"]["dt_s"] = json!(-0.02)), "solver.dt_s"),
        ("tolerance 1", edited(&good, |m| m["solver"]["rel_tol"] = json!(1.0)), "solver.rel_tol"),
        ("no iterations", edited(&good, |m| m["solver"]["max_iter"] = json!(0)), "solver.max_iter"),
        ("negative damping", edited(&good, |m| m["solver"]["rayleigh_mass"] = json!(-1.0)), "solver.rayleigh_mass"),
        ("huge spatula", edited(&good, |m| m["instruments"][0]["length_m"] = json!(1e300)), "length_m"),
        ("zero-thickness spatula", edited(&good, |m| m["instruments"][1]["thickness_m"] = json!(0.0)), "thickness_m"),
        (
            "quaternion not unit",
            edited(&good, |m| {
                let mot = m["instruments"][0]["motion"].as_object_mut().expect("motion");
                let (_, v) = mot.iter_mut().next().expect("a motion");
                v["start"]["orientation"] = json!([2.0, 0.0, 0.0, 0.0]);
            }),
            "unit quaternion",
        ),
        (
            "keyframes out of order",
            edited(&good, |m| {
                let pose = json!({"position_m": [0.0, 0.0, 0.0], "orientation": [1.0, 0.0, 0.0, 0.0]});
                m["instruments"][0]["motion"] =
                    json!({"keyframes": [{"time_s": 0.5, "pose": pose}, {"time_s": 0.2, "pose": pose}]});
            }),
            "keyframes[1].time_s",
        ),
        ("no keyframes", edited(&good, |m| m["instruments"][0]["motion"] = json!({"keyframes": []})), "no keyframes"),
        (
            "spatula a kilometre away",
            edited(&good, |m| {
                let mot = m["instruments"][1]["motion"].as_object_mut().expect("motion");
                let (_, v) = mot.iter_mut().next().expect("a motion");
                v["start"]["position_m"] = json!([1000.0, 0.0, 0.0]);
            }),
            "position_m",
        ),
        (
            "two instruments with one name",
            edited(&good, |m| m["instruments"][1]["name"] = m["instruments"][0]["name"].clone()),
            "names must be unique",
        ),
        (
            "an instrument named as a group",
            edited(&good, |m| m["instruments"][0]["name"] = m["groups"][0]["group"]["name"].clone()),
            "names must be unique",
        ),
        (
            "negative friction",
            edited(&good, |m| m["instruments"][0]["friction"] = json!({"coulomb": -0.5})),
            "friction",
        ),
        (
            "more materials than a region id holds",
            edited(&good, |m| {
                let mat = m["materials"][0].clone();
                m["materials"] = Value::Array(vec![mat; 65_537]);
            }),
            "65537 materials",
        ),
        (
            "shape that overflows",
            edited(&good, |m| m["arrays"][0]["shape"] = json!([1u64 << 40, 1u64 << 40])),
            "overflows",
        ),
        ("node count that overflows", edited(&good, |m| m["num_nodes"] = json!(u64::MAX / 2)), "too large"),
    ];
    let mut cases: Vec<(String, Vec<u8>, &str)> = edits.into_iter().map(|(w, b, e)| (w.to_string(), b, e)).collect();
    // An array listed twice, and one the schema does not have (each with its data).
    for (what, name, expect) in
        [("an array listed twice", None, "listed twice"), ("an unknown array", Some("velocities"), "velocities")]
    {
        let mut p = Parts::of(&good);
        let mut e = p.manifest["arrays"][1].clone();
        if let Some(n) = name {
            e["name"] = json!(n);
        }
        p.manifest["arrays"].as_array_mut().expect("arrays").push(e);
        p.arrays.push(p.arrays[1].clone());
        cases.push((what.into(), p.seal(&[]), expect));
    }
    all_refused(&cases);
}

#[test]
fn arrays_that_do_not_mean_what_they_say_are_refused() {
    let good = good();
    let mut cases: Vec<(String, Vec<u8>, &str)> = Vec::new();
    // Two upper blocks' destinations swapped (4.4 m of displacement before this check).
    let mut p = Parts::of(&good);
    let mut dst = p.u32s("lists.upper_dst");
    dst.swap(2, 2 * 500);
    dst.swap(3, 2 * 500 + 1);
    p.set_u32s("lists.upper_dst", &dst);
    cases.push(("swapped reduction destinations".into(), p.seal(&[]), "lists.upper_dst"));
    // A diagonal block replaced by a neighbour's column.
    let mut p = Parts::of(&good);
    let (row_ptr, mut cols) = (p.u32s("pattern.row_ptr"), p.u32s("pattern.cols"));
    let r = 100usize;
    let k = (row_ptr[r]..row_ptr[r + 1]).find(|&k| cols[k as usize] == r as u32).expect("diagonal") as usize;
    cols[k] = cols[k - 1];
    p.set_u32s("pattern.cols", &cols);
    cases.push(("a diagonal block removed".into(), p.seal(&[]), "pattern.cols"));
    // An array pointed at another's bytes (same length: the node lists' offsets at the pattern's).
    let mut p = Parts::of(&good);
    let (a, b) = (p.index("pattern.row_ptr"), p.index("lists.node_ptr"));
    let sealed = Parts::of(&p.seal(&[]));
    p.manifest = sealed.manifest;
    p.manifest["arrays"][b]["offset"] = p.manifest["arrays"][a]["offset"].clone();
    p.arrays[b] = p.arrays[a].clone();
    cases.push(("an array over another's bytes".into(), p.seal(&["lists.node_ptr"]), "overlap"));
    // Precomputed values edited by 1%: one element's gradients, volume, coefficients, a mass.
    for (name, item, width, expect) in [
        ("grads", 333, 12, "element 333: stored gradients"),
        ("volume_m3", 77, 1, "element 77: stored volume"),
        ("stiffness_coef", 999, 12, "element 999: stored stiffness coefficients"),
        ("mass_kg", 4000, 1, "node 4000: stored mass"),
    ] {
        let mut p = Parts::of(&good);
        let mut v = p.f64s(name);
        // The item's largest entry (a structured grid has zero gradient components).
        let range = item * width..(item + 1) * width;
        let index = range.clone().max_by(|&a, &b| v[a].abs().total_cmp(&v[b].abs())).expect("entries");
        assert!(v[index] != 0.0, "{name} {item}");
        v[index] *= 1.01;
        p.set_f64s(name, &v);
        cases.push((format!("{name} edited"), p.seal(&[]), expect));
    }
    // Gradients that no longer sum to zero by a tiny amount the range checks cannot see.
    let mut p = Parts::of(&good);
    let mut g = p.f64s("grads");
    g[0] += 1e-6 * g[0].abs().max(1.0);
    p.set_f64s("grads", &g);
    cases.push(("gradients off by 1e-6".into(), p.seal(&[]), "element 0: stored gradients"));
    // Two node slots swapped between nodes, two matrix slots swapped between blocks.
    let mut p = Parts::of(&good);
    let (ptr, mut src) = (p.u32s("lists.node_ptr"), p.u32s("lists.node_src"));
    src.swap(ptr[10] as usize, ptr[2000] as usize);
    p.set_u32s("lists.node_src", &src);
    cases.push(("node slots swapped".into(), p.seal(&[]), "lists.node_src"));
    let mut p = Parts::of(&good);
    let (ptr, mut src) = (p.u32s("lists.upper_ptr"), p.u32s("lists.upper_src"));
    src.swap(ptr[10] as usize, ptr[3000] as usize);
    p.set_u32s("lists.upper_src", &src);
    cases.push(("matrix slots swapped".into(), p.seal(&[]), "lists.upper_src"));
    // A stiffness scale that does not fit the elements.
    let mut p = Parts::of(&good);
    p.manifest["stiffness_scale"] = json!(p.manifest["stiffness_scale"].as_f64().expect("f64") * 2.0);
    cases.push(("stiffness scale doubled".into(), p.seal(&[]), "stiffness_scale"));
    all_refused(&cases);
}
