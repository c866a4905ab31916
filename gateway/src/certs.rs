//! `flock gateway certs`: a test certificate authority and a certificate per host for the
//! gateways' mutual TLS. Each host's certificate has the host's name as its common name
//! (what `--allow` matches: Zenoh's access control compares the peer certificate's common
//! name) and as a DNS subject alternative name; version 3, ECDSA P-256, usable to listen
//! and to connect (server and client authentication), signed by the CA.
//!
//! An authority already in the folder (ca.pem and ca.key) signs the new names, so that a host
//! can be added later; a key already there is never overwritten without `--force`.

use anyhow::{Context, Result, ensure};
use rcgen::{
    BasicConstraints, CertificateParams, DistinguishedName, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose, PublicKeyData, SanType,
};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// The flags of `flock gateway certs`.
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct CertsArgs {
    /// Folder to write into (created if missing); a CA already there (ca.pem, ca.key) signs
    /// the new names.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// A host's name (repeat the flag): writes NAME.pem and NAME.key; the name is what the
    /// other hosts' `--allow` gives. Letters, digits, '.' and '-'.
    #[arg(long = "name", value_name = "NAME", required = true)]
    pub names: Vec<String>,
    /// Overwrite a NAME.key (and its NAME.pem) that exists already, or an incomplete CA.
    #[arg(long)]
    pub force: bool,
}

/// What `certs` wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct Written {
    /// Whether the authority was made now (false: the one in the folder signed).
    pub new_ca: bool,
    /// Every file written, in order.
    pub files: Vec<PathBuf>,
}

/// A usage error (exit 2) as opposed to a failure to write (exit 1).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct Usage(pub String);

/// The common name of the authorities `certs` makes.
pub const CA_NAME: &str = "flock gateway test CA";

/// How long the certificates are valid from now (10 years), and how far back (a day of
/// clock skew between hosts).
const VALID_FOR: Duration = Duration::from_secs(3650 * 86_400);
const SKEW: Duration = Duration::from_secs(86_400);

/// Checks a host name: 1-64 of `[A-Za-z0-9.-]`, not starting with '.' or '-', and not `ca`
/// (the authority's files).
pub fn check_name(n: &str) -> Result<(), Usage> {
    let ok = (1..=64).contains(&n.len())
        && n.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'.' || b == b'-')
        && !n.starts_with(['.', '-'])
        && !n.eq_ignore_ascii_case("ca");
    if ok {
        Ok(())
    } else {
        Err(Usage(format!(
            "--name {n:?}: a name is 1-64 letters, digits, '.' and '-' (not starting with '.' or '-', and not \"ca\")"
        )))
    }
}

/// Writes the authority (unless one is in `a.out`) and each name's certificate and key.
pub fn make(a: &CertsArgs) -> Result<Written> {
    for (i, n) in a.names.iter().enumerate() {
        check_name(n)?;
        if a.names[..i].iter().any(|m| m.eq_ignore_ascii_case(n)) {
            return Err(Usage(format!("--name {n} is given twice")).into());
        }
    }
    let dir = &a.out;
    let (ca_pem, ca_key) = (dir.join("ca.pem"), dir.join("ca.key"));
    let reuse = match (ca_pem.exists(), ca_key.exists()) {
        (true, true) => true,
        (false, false) => false,
        _ if a.force => false,
        (pem, _) => {
            let (has, lacks) = if pem { ("ca.pem", "ca.key") } else { ("ca.key", "ca.pem") };
            return Err(Usage(format!(
                "{} has {has} but no {lacks}: give both to sign with that authority, or --force to make a new one",
                dir.display()
            ))
            .into());
        }
    };
    for n in &a.names {
        let key = dir.join(format!("{n}.key"));
        if key.exists() && !a.force {
            return Err(Usage(format!("{} exists: give --force to replace it", key.display())).into());
        }
    }
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let now = SystemTime::now();
    let mut files = Vec::new();
    let (ca_key_pair, ca_cert_pem) = if reuse {
        let key_text = std::fs::read_to_string(&ca_key).with_context(|| format!("cannot read {}", ca_key.display()))?;
        let cert_text =
            std::fs::read_to_string(&ca_pem).with_context(|| format!("cannot read {}", ca_pem.display()))?;
        let key = KeyPair::from_pem(&key_text).with_context(|| format!("{}: not a private key", ca_key.display()))?;
        (key, cert_text)
    } else {
        let key = KeyPair::generate_for(&rcgen::PKCS_ECDSA_P256_SHA256).context("cannot generate the CA's key")?;
        let mut p = CertificateParams::default();
        p.distinguished_name = DistinguishedName::new();
        p.distinguished_name.push(DnType::CommonName, CA_NAME);
        p.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
        p.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign, KeyUsagePurpose::DigitalSignature];
        set_validity(&mut p, now);
        let cert = p.self_signed(&key).context("cannot sign the CA's certificate")?;
        write_key(&ca_key, &key.serialize_pem())?;
        write_public(&ca_pem, &cert.pem())?;
        files.extend([ca_pem.clone(), ca_key.clone()]);
        (key, cert.pem())
    };
    let ca_der = pem::parse(&ca_cert_pem).with_context(|| format!("{}: not a PEM certificate", ca_pem.display()))?;
    ensure!(
        contains(ca_der.contents(), ca_key_pair.der_bytes()),
        "{} is not the key of {}: they are of different authorities",
        ca_key.display(),
        ca_pem.display()
    );
    let issuer = Issuer::from_ca_cert_pem(&ca_cert_pem, &ca_key_pair)
        .with_context(|| format!("{}: not a CA certificate rcgen can read", ca_pem.display()))?;
    for n in &a.names {
        let key = KeyPair::generate_for(&rcgen::PKCS_ECDSA_P256_SHA256)
            .with_context(|| format!("cannot generate the key of {n}"))?;
        let mut p = CertificateParams::default();
        p.distinguished_name = DistinguishedName::new();
        p.distinguished_name.push(DnType::CommonName, n.as_str());
        p.subject_alt_names =
            vec![SanType::DnsName(n.as_str().try_into().with_context(|| format!("{n}: not a DNS name"))?)];
        p.is_ca = IsCa::ExplicitNoCa;
        p.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        // The same certificate listens and connects.
        p.extended_key_usages = vec![ExtendedKeyUsagePurpose::ServerAuth, ExtendedKeyUsagePurpose::ClientAuth];
        p.use_authority_key_identifier_extension = true;
        set_validity(&mut p, now);
        let cert = p.signed_by(&key, &issuer).with_context(|| format!("cannot sign the certificate of {n}"))?;
        let (cert_path, key_path) = (dir.join(format!("{n}.pem")), dir.join(format!("{n}.key")));
        write_key(&key_path, &key.serialize_pem())?;
        write_public(&cert_path, &cert.pem())?;
        files.extend([cert_path, key_path]);
    }
    Ok(Written { new_ca: !reuse, files })
}

fn set_validity(p: &mut CertificateParams, now: SystemTime) {
    let epoch = rcgen::date_time_ymd(1970, 1, 1);
    let since = now.duration_since(UNIX_EPOCH).unwrap_or_default();
    (p.not_before, p.not_after) = (epoch + since.saturating_sub(SKEW), epoch + since + VALID_FOR);
}

fn contains(haystack: &[u8], needle: &[u8]) -> bool {
    !needle.is_empty() && haystack.windows(needle.len()).any(|w| w == needle)
}

/// A private key: readable by its owner only (0600), whatever the file was before.
fn write_key(path: &Path, text: &str) -> Result<()> {
    use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .mode(0o600)
        .open(path)
        .with_context(|| format!("cannot write {}", path.display()))?;
    f.set_permissions(std::fs::Permissions::from_mode(0o600))
        .with_context(|| format!("cannot make {} private", path.display()))?;
    f.write_all(text.as_bytes()).with_context(|| format!("cannot write {}", path.display()))
}

fn write_public(path: &Path, text: &str) -> Result<()> {
    std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
}

/// `flock gateway certs`: writes the files and says which; exit 2 for a usage error.
pub fn main(a: &CertsArgs) -> std::process::ExitCode {
    match make(a) {
        Ok(w) => {
            let dir = a.out.display();
            if w.new_ca {
                println!(
                    "{dir}/ca.pem, {dir}/ca.key: a new test CA (keep ca.key on this host; every host needs ca.pem)"
                );
            } else {
                println!("{dir}/ca.pem, {dir}/ca.key: the CA already there signed");
            }
            for n in &a.names {
                println!(
                    "{dir}/{n}.pem, {dir}/{n}.key: host {n} (--tls-cert, --tls-key there; --allow {n} on the others)"
                );
            }
            std::process::ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("gateway certs: error: {e:#}");
            std::process::ExitCode::from(if e.is::<Usage>() { 2 } else { 1 })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_file_and_dns_safe() {
        for ok in ["learner-host", "flock-host", "a", "host.example.org", "h1"] {
            assert!(check_name(ok).is_ok(), "{ok}");
        }
        for bad in ["", "ca", "CA", "../x", "a/b", ".hidden", "-x", "a b", "ü", &"x".repeat(65)] {
            assert!(check_name(bad).is_err(), "{bad}");
        }
    }

    fn args(out: &Path, names: &[&str], force: bool) -> CertsArgs {
        CertsArgs { out: out.to_path_buf(), names: names.iter().map(|n| n.to_string()).collect(), force }
    }

    fn usage(r: Result<Written>) -> String {
        let e = r.unwrap_err();
        assert!(e.is::<Usage>(), "a usage error: {e:#}");
        e.to_string()
    }

    #[test]
    fn an_authority_in_the_folder_signs_later_names_and_keys_stay_unless_forced() {
        use std::os::unix::fs::PermissionsExt;
        let dir = std::env::temp_dir().join(format!("gateway-certs-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let w = make(&args(&dir, &["a", "b"], false)).unwrap();
        assert!(w.new_ca);
        let names: Vec<_> = w.files.iter().map(|f| f.file_name().unwrap().to_str().unwrap().to_string()).collect();
        assert_eq!(names, ["ca.pem", "ca.key", "a.pem", "a.key", "b.pem", "b.key"]);
        for k in ["ca.key", "a.key", "b.key"] {
            assert_eq!(std::fs::metadata(dir.join(k)).unwrap().permissions().mode() & 0o777, 0o600, "{k}");
        }
        let ca = std::fs::read(dir.join("ca.pem")).unwrap();
        // A host added later: the same authority signs it.
        let w = make(&args(&dir, &["c"], false)).unwrap();
        assert!(!w.new_ca);
        assert_eq!(std::fs::read(dir.join("ca.pem")).unwrap(), ca);
        // Issued by the one authority (its name in the certificate; `openssl verify -CAfile
        // ca.pem` and the network tests' TLS check the signatures).
        let issuer = |n: &str| {
            let der = pem::parse(std::fs::read_to_string(dir.join(format!("{n}.pem"))).unwrap()).unwrap();
            contains(der.contents(), CA_NAME.as_bytes())
        };
        assert!(issuer("a") && issuer("c"));
        // An existing key is kept, unless --force; names are checked before anything is written.
        let key = std::fs::read(dir.join("a.key")).unwrap();
        assert!(usage(make(&args(&dir, &["d", "a"], false))).contains("--force"));
        assert!(!dir.join("d.key").exists(), "nothing written");
        assert!(usage(make(&args(&dir, &["x", "x"], false))).contains("twice"));
        assert!(usage(make(&args(&dir, &["ca"], false))).contains("not \"ca\""));
        make(&args(&dir, &["a"], true)).unwrap();
        assert_ne!(std::fs::read(dir.join("a.key")).unwrap(), key);
        // A key that is not the authority's: refused (its certificates would not verify).
        std::fs::copy(dir.join("a.key"), dir.join("ca.key")).unwrap();
        let e = make(&args(&dir, &["e"], false)).unwrap_err().to_string();
        assert!(e.contains("different authorities"), "{e}");
        // Half an authority: refused, unless --force makes a new one.
        std::fs::remove_file(dir.join("ca.key")).unwrap();
        assert!(usage(make(&args(&dir, &["e"], false))).contains("ca.pem but no ca.key"));
        assert!(make(&args(&dir, &["e"], true)).unwrap().new_ca);
        assert_ne!(std::fs::read(dir.join("ca.pem")).unwrap(), ca);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
