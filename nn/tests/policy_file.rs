//! Policy files: round trip, determinism, every malformed input named in the brief, and
//! atomic saves.

mod common;
use common::*;
use nn::{Activation, MlpSpec, NnError, PolicyFile, Workspace, spec_input_scale};
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use std::collections::{BTreeMap, HashMap};
use std::path::PathBuf;

fn policy(spec: MlpSpec, seed: u64) -> PolicyFile {
    let inputs = spec.inputs();
    let mut metadata = BTreeMap::new();
    metadata.insert("method".to_string(), "cacer-dp".to_string());
    metadata.insert("seed".to_string(), seed.to_string());
    PolicyFile {
        mlp: random_mlp(spec, seed),
        input_scale: if inputs == 6 { spec_input_scale() } else { vec![0.5; inputs] },
        metadata,
    }
}

fn deep() -> PolicyFile {
    policy(MlpSpec::deep(6, Activation::Tanh), 1)
}

/// A file's tensors and metadata, to be edited and re-encoded with the safetensors crate.
struct Parts {
    tensors: Vec<(String, Dtype, Vec<usize>, Vec<u8>)>,
    meta: HashMap<String, String>,
}

impl Parts {
    fn of(p: &PolicyFile) -> Parts {
        let bytes = p.to_bytes().unwrap();
        let st = SafeTensors::deserialize(&bytes).unwrap();
        let (_, header) = SafeTensors::read_metadata(&bytes).unwrap();
        let tensors =
            st.tensors().into_iter().map(|(n, v)| (n, v.dtype(), v.shape().to_vec(), v.data().to_vec())).collect();
        Parts { tensors, meta: header.metadata().clone().unwrap() }
    }

    fn tensor(&mut self, name: &str) -> &mut (String, Dtype, Vec<usize>, Vec<u8>) {
        self.tensors.iter_mut().find(|t| t.0 == name).unwrap()
    }

    fn bytes(&self) -> Vec<u8> {
        let views: Vec<(String, TensorView<'_>)> =
            self.tensors.iter().map(|(n, d, s, b)| (n.clone(), TensorView::new(*d, s.clone(), b).unwrap())).collect();
        safetensors::serialize(views, &Some(self.meta.clone())).unwrap()
    }

    /// Decodes and returns the error message (panics if decoding succeeds).
    fn error(&self) -> String {
        load_err(&self.bytes())
    }
}

fn load_err(bytes: &[u8]) -> String {
    match PolicyFile::from_bytes(bytes) {
        Ok(_) => panic!("decoding should have failed"),
        Err(e) => e.to_string(),
    }
}

fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn has_all(msg: &str, words: &[&str]) {
    for w in words {
        assert!(msg.contains(w), "message {msg:?} should mention {w:?}");
    }
}

fn tmp_dir(test: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("nn-policy-{test}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn round_trip_keeps_every_bit_and_action() {
    for p in [deep(), policy(MlpSpec::cacla(6, Activation::Tanh), 2), policy(MlpSpec::deep(7, Activation::Identity), 3)]
    {
        let bytes = p.to_bytes().unwrap();
        assert_eq!(bytes, p.to_bytes().unwrap(), "encoding is deterministic");
        let q = PolicyFile::from_bytes(&bytes).unwrap();
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(q.mlp.params()), bits(p.mlp.params()));
        assert_eq!(q, p);
        let (mut wa, mut wb) = (Workspace::new(), Workspace::new());
        let z: Vec<f64> = (0..p.mlp.spec().inputs()).map(|i| 30.0 - 11.0 * i as f64).collect();
        if p.mlp.spec().outputs() == 1 {
            assert_eq!(p.act(&z, &mut wa).to_bits(), q.act(&z, &mut wb).to_bits());
        }
    }
}

#[test]
fn file_layout_is_the_documented_one() {
    let p = deep();
    let bytes = p.to_bytes().unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    assert_eq!(n % 8, 0, "header padded to 8 bytes");
    // The data section starts with the flat parameter buffer, byte for byte.
    let data = &bytes[8 + n..];
    assert_eq!(&data[..4 * p.mlp.params().len()], &f32_bytes(p.mlp.params())[..]);
    let parts = Parts::of(&p);
    let meta = &parts.meta;
    assert_eq!(meta["format"], "flock-policy");
    assert_eq!(meta["format_version"], "1");
    assert_eq!(meta["sizes"], "6,256,256,128,1");
    assert_eq!(meta["hidden_activation"], "relu");
    assert_eq!(meta["output_activation"], "tanh");
    assert_eq!(meta["method"], "cacer-dp");
    let mut names: Vec<_> = parts.tensors.iter().map(|t| (t.0.clone(), t.2.clone())).collect();
    names.sort();
    assert_eq!(names[0], ("input_scale".to_string(), vec![6]));
    assert!(names.contains(&("layers.1.weight".to_string(), vec![256, 256])));
    assert_eq!(names.len(), 9);
    assert!(parts.tensors.iter().all(|t| t.1 == Dtype::F32));
}

#[test]
fn act_normalises_raw_z_with_the_files_scale() {
    let p = deep();
    let z = [55.0, -42.0, 0.5, -0.2, 0.1, 0.26];
    let scaled: Vec<f32> = z.iter().zip(&p.input_scale).map(|(&z, &s)| (z * f64::from(s)) as f32).collect();
    assert!((scaled[0] - 0.55).abs() < 1e-6 && (scaled[2] - (0.5 / std::f64::consts::PI) as f32).abs() < 1e-6);
    let mut ws = Workspace::new();
    let want = p.mlp.forward(&scaled, 1, &mut ws)[0];
    let got = p.act(&z, &mut ws);
    assert_eq!(got, want);
    assert!((-1.0..=1.0).contains(&got));
}

#[test]
fn garbage_and_truncation_are_rejected() {
    let bytes = deep().to_bytes().unwrap();
    has_all(&load_err(&[]), &["safetensors", "8-byte"]);
    has_all(&load_err(b"hello world, not a policy"), &["safetensors"]);
    let garbage: Vec<u8> = (0..4096u32).map(|i| (i.wrapping_mul(2654435761) >> 13) as u8).collect();
    has_all(&load_err(&garbage), &["safetensors"]);
    has_all(&load_err(&bytes[..bytes.len() - 4]), &["safetensors", "truncated"]);
    has_all(&load_err(&bytes[..40]), &["safetensors", "truncated"]);
    let mut trailing = bytes.clone();
    trailing.push(0);
    has_all(&load_err(&trailing), &["trailing"]);
}

#[test]
fn format_and_version_are_checked() {
    let mut parts = Parts::of(&deep());
    parts.meta.insert("format_version".into(), "2".into());
    has_all(&parts.error(), &["format_version", "\"2\"", "expected 1"]);
    parts.meta.remove("format_version");
    has_all(&parts.error(), &["format_version", "no"]);
    parts.meta.insert("format_version".into(), "1".into());
    parts.meta.insert("format".into(), "pytorch".into());
    has_all(&parts.error(), &["format", "pytorch", "flock-policy"]);
    parts.meta.clear();
    has_all(&parts.error(), &["\"format\""]);
}

#[test]
fn bad_spec_metadata_is_rejected() {
    let mut parts = Parts::of(&deep());
    parts.meta.insert("sizes".into(), "6,abc".into());
    has_all(&parts.error(), &["sizes", "6,abc"]);
    parts.meta.insert("sizes".into(), "6,256,256,128,1".into());
    parts.meta.insert("hidden_activation".into(), "gelu".into());
    has_all(&parts.error(), &["hidden_activation", "gelu", "relu, tanh or identity"]);
}

#[test]
fn missing_extra_and_misshapen_tensors_are_rejected() {
    let good = Parts::of(&deep());

    let mut p = Parts { tensors: good.tensors.clone(), meta: good.meta.clone() };
    p.tensors.retain(|t| t.0 != "layers.1.bias");
    has_all(&p.error(), &["no tensor \"layers.1.bias\"", "[256]"]);

    let mut p = Parts { tensors: good.tensors.clone(), meta: good.meta.clone() };
    p.tensors.retain(|t| t.0 != "input_scale");
    has_all(&p.error(), &["input_scale"]);

    let mut p = Parts { tensors: good.tensors.clone(), meta: good.meta.clone() };
    p.tensors.push(("layers.4.weight".into(), Dtype::F32, vec![1, 1], f32_bytes(&[0.0])));
    has_all(&p.error(), &["layers.4.weight", "do not account"]);

    // A 6-64-1 net in a file whose sizes claim the deep net.
    let mut small =
        Parts::of(&policy(MlpSpec { sizes: vec![6, 64, 1], hidden: Activation::Relu, output: Activation::Tanh }, 4));
    small.meta.insert("sizes".into(), "6,256,256,128,1".into());
    has_all(&small.error(), &["layers.0.weight", "[64, 6]", "expected [256, 6]"]);
    // Same layer count, other widths.
    small.meta.insert("sizes".into(), "6,32,1".into());
    has_all(&small.error(), &["layers.0.weight", "[64, 6]", "expected [32, 6]"]);
    // Fewer layers than the tensors hold.
    let mut p = Parts { tensors: good.tensors.clone(), meta: good.meta.clone() };
    p.meta.insert("sizes".into(), "6,256,1".into());
    has_all(&p.error(), &["layers.1.weight", "[256, 256]", "expected [1, 256]"]);

    let mut p = Parts { tensors: good.tensors.clone(), meta: good.meta.clone() };
    let t = p.tensor("layers.3.bias");
    t.1 = Dtype::F64;
    t.3 = 0.25f64.to_le_bytes().to_vec();
    has_all(&p.error(), &["layers.3.bias", "F64", "expected F32"]);

    let mut p = Parts { tensors: good.tensors.clone(), meta: good.meta.clone() };
    let t = p.tensor("input_scale");
    t.2 = vec![5];
    t.3 = f32_bytes(&[0.01; 5]);
    has_all(&p.error(), &["input_scale has 5 entries", "6 inputs"]);
}

#[test]
fn non_finite_values_are_rejected() {
    for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        let mut p = Parts::of(&deep());
        let t = p.tensor("layers.2.weight");
        t.3[4 * 77..4 * 78].copy_from_slice(&bad.to_le_bytes());
        has_all(&p.error(), &["layers.2.weight", "non-finite", "index 77"]);

        let mut p = Parts::of(&deep());
        p.tensor("input_scale").3[..4].copy_from_slice(&bad.to_le_bytes());
        has_all(&p.error(), &["input_scale", "non-finite"]);

        // And the writer refuses to produce such a file in the first place.
        let mut q = deep();
        q.mlp.params_mut()[5] = bad;
        has_all(&q.to_bytes().unwrap_err().to_string(), &["layers.0.weight", "index 5"]);
    }
}

#[test]
fn writer_checks_scale_length_and_reserved_keys() {
    let mut p = deep();
    p.input_scale.pop();
    assert!(matches!(p.to_bytes(), Err(NnError::InputScaleLen { expected: 6, found: 5 })));
    let mut p = deep();
    p.metadata.insert("sizes".into(), "1,2".into());
    has_all(&p.to_bytes().unwrap_err().to_string(), &["\"sizes\"", "reserved"]);
}

#[test]
fn expect_spec_names_both_shapes() {
    let p = deep();
    p.expect_spec(&MlpSpec::deep(6, Activation::Tanh)).unwrap();
    let msg = p.expect_spec(&MlpSpec::cacla(6, Activation::Tanh)).unwrap_err().to_string();
    has_all(&msg, &["expected 6-32-1 tanh/tanh", "found 6-256-256-128-1 relu/tanh"]);
    let msg = p.expect_spec(&MlpSpec::deep(6, Activation::Identity)).unwrap_err().to_string();
    has_all(&msg, &["relu/identity", "relu/tanh"]);
}

#[test]
fn save_and_load_through_a_file() {
    let dir = tmp_dir("save");
    let path = dir.join("actor.safetensors");
    let p = deep();
    p.save(&path).unwrap();
    assert_eq!(PolicyFile::load(&path).unwrap(), p);
    assert_eq!(std::fs::read(&path).unwrap(), p.to_bytes().unwrap());
    assert!(!dir.join("actor.safetensors.tmp").exists(), "no temporary left behind");
    // Overwrite with another policy.
    let q = policy(MlpSpec::cacla(6, Activation::Tanh), 9);
    q.save(&path).unwrap();
    assert_eq!(PolicyFile::load(&path).unwrap(), q);
    let missing = dir.join("nope.safetensors");
    has_all(&PolicyFile::load(&missing).unwrap_err().to_string(), &["reading", "nope.safetensors"]);
}

#[test]
fn a_failed_save_leaves_the_old_file_whole() {
    let dir = tmp_dir("atomic");
    let path = dir.join("actor.safetensors");
    let old = deep();
    old.save(&path).unwrap();
    let before = std::fs::read(&path).unwrap();

    // Invalid policy: refused before anything is written.
    let mut bad = policy(MlpSpec::cacla(6, Activation::Tanh), 5);
    bad.mlp.params_mut()[0] = f32::NAN;
    assert!(bad.save(&path).is_err());
    assert_eq!(std::fs::read(&path).unwrap(), before);

    // The temporary cannot be created (a directory is in the way): the write fails, and
    // the file at `path` is still the old, complete one.
    std::fs::create_dir(dir.join("actor.safetensors.tmp")).unwrap();
    let good = policy(MlpSpec::cacla(6, Activation::Tanh), 6);
    has_all(&good.save(&path).unwrap_err().to_string(), &["writing", "actor.safetensors.tmp"]);
    assert_eq!(std::fs::read(&path).unwrap(), before);
    assert_eq!(PolicyFile::load(&path).unwrap(), old);
}
