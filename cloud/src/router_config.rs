//! The zenoh router's configuration for one fleet (`fly0-cloud
//! router-config`): a TLS listener only, mutual TLS against the
//! deployment's CA, and access control that denies everything not allowed
//! below, by certificate common name.
//!
//! Flows are the router's: *ingress* is what a holder sends to the router,
//! *egress* what the router forwards to it. zenoh allows a message when an
//! allow rule's key expression includes the message's (a declaration on
//! `fly0/uav/*/status` needs a rule on `fly0/uav/*/status` or wider).
//!
//! | identity | may send | may receive |
//! |---|---|---|
//! | drone `U` | puts, subscriptions under `fly0/uav/U/**`; grounding queries on `fly0/uav/U/grounding/**`; its mission queryable and the replies on `fly0/uav/U/mission`; a watch of `fly0/cloud/replica/*` | replies to its groundings, mission queries, its own keys' data and subscriptions, replica tokens |
//! | replica `R` | the grounding queryables `fly0/uav/*/grounding` and `…/grounding/replica/R`, their replies, its token `fly0/cloud/replica/R` | grounding queries on those keys |
//! | operator | mission queries `fly0/uav/*/mission`, a status subscription `fly0/uav/*/status`, a watch of the replicas | mission replies, status, replica tokens |
//!
//! Not allowed to anyone: another drone's keys, a grounding queryable or a
//! replica token except by a replica of that name, the admin space `@/**`.
//! Nothing more is allowed than the fleet uses: each allowed message of each
//! rule, removed in turn, breaks one of the fleet's paths
//! (`cloud/tests/secure_router.rs`, `every_allowed_message_is_used`); the
//! router's declarations of queryables to clients and liveliness queries
//! are not needed and stay denied (a drone does need its subscribers' declarations: a
//! declared publisher sends only while it knows of one).
//! zenoh 1.10 has no per-identity substitution in key expressions, so the
//! rules name every drone and replica: adding one is a new certificate, a
//! regenerated file and a router restart.

use fly0_proto::keys::{self, KeyId};
use serde_json::{json, Value};

/// The identities one router serves.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Fleet {
    /// Drones (UAV ids = certificate common names).
    pub uavs: Vec<KeyId>,
    /// Cloud replicas (replica ids = common names).
    pub replicas: Vec<KeyId>,
    /// Operator clients (common names).
    pub operators: Vec<KeyId>,
}

/// Where the router listens and finds its files.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RouterSetup {
    /// TLS endpoints to listen on (`tls/0.0.0.0:7447`).
    pub listen: Vec<String>,
    /// The PKI folder as the router sees it (`/etc/zenoh/pki`).
    pub pki_dir: String,
    /// The router's own certificate name in that folder (`zenohd` →
    /// `zenohd.pem`, `zenohd.key`).
    pub router_name: String,
}

/// Why a router configuration cannot be written.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RouterConfigError {
    /// A listen endpoint is not TLS.
    #[error("listen endpoint {0:?} is not a tls/ one: the router takes no plain connections")]
    PlainListen(String),
    /// Nothing to listen on.
    #[error("no listen endpoint")]
    NoListen,
    /// One name under two roles (its rules would merge).
    #[error("{0:?} is named under two roles; every identity has one")]
    TwoRoles(String),
}

const ALL_REPLICAS: &str = keys::CLOUD_REPLICAS_ALL;

fn rule(id: String, flow: &str, messages: &[&str], key_exprs: Vec<String>) -> Value {
    json!({
        "id": id,
        "permission": "allow",
        "flows": [flow],
        "messages": messages,
        "key_exprs": key_exprs,
    })
}

/// The rules of one identity: (rule, subject) pairs share the id prefix.
fn uav_rules(uav: &KeyId) -> Vec<Value> {
    let own = format!("{}/uav/{uav}/**", keys::ROOT);
    let grounding = format!("{}/**", keys::grounding(uav));
    let mission = keys::mission(uav);
    let id = |s: &str| format!("uav-{uav}-{s}");
    vec![
        rule(
            id("in-own"),
            "ingress",
            &["put", "declare_subscriber"],
            vec![own.clone()],
        ),
        rule(
            id("in-ground"),
            "ingress",
            &["query"],
            vec![grounding.clone()],
        ),
        rule(
            id("in-mission"),
            "ingress",
            &["declare_queryable", "reply"],
            vec![mission.clone()],
        ),
        rule(
            id("in-watch"),
            "ingress",
            &["declare_liveliness_subscriber"],
            vec![ALL_REPLICAS.into()],
        ),
        // The subscriptions too: a declared publisher (the edge's status,
        // a driver's sensor stream) sends only while it knows a subscriber.
        rule(
            id("out-own"),
            "egress",
            &["put", "declare_subscriber"],
            vec![own],
        ),
        rule(id("out-ground"), "egress", &["reply"], vec![grounding]),
        rule(id("out-mission"), "egress", &["query"], vec![mission]),
        rule(
            id("out-watch"),
            "egress",
            &["liveliness_token"],
            vec![ALL_REPLICAS.into()],
        ),
    ]
}

fn replica_rules(replica: &KeyId) -> Vec<Value> {
    let grounding = vec![
        keys::GROUNDING_ALL_UAVS.to_owned(),
        keys::grounding_at_replica_all_uavs(replica),
    ];
    let id = |s: &str| format!("replica-{replica}-{s}");
    vec![
        rule(
            id("in-serve"),
            "ingress",
            &["declare_queryable", "reply"],
            grounding.clone(),
        ),
        rule(
            id("in-token"),
            "ingress",
            &["liveliness_token"],
            vec![keys::cloud_replica(replica)],
        ),
        rule(id("out-serve"), "egress", &["query"], grounding),
    ]
}

fn operator_rules() -> Vec<Value> {
    let missions = format!("{}/uav/*/mission", keys::ROOT);
    let statuses = format!("{}/uav/*/status", keys::ROOT);
    vec![
        rule(
            "operator-in-mission".into(),
            "ingress",
            &["query"],
            vec![missions.clone()],
        ),
        rule(
            "operator-in-status".into(),
            "ingress",
            &["declare_subscriber"],
            vec![statuses.clone()],
        ),
        rule(
            "operator-in-watch".into(),
            "ingress",
            &["declare_liveliness_subscriber"],
            vec![ALL_REPLICAS.into()],
        ),
        rule(
            "operator-out-mission".into(),
            "egress",
            &["reply"],
            vec![missions],
        ),
        rule(
            "operator-out-status".into(),
            "egress",
            &["put"],
            vec![statuses],
        ),
        rule(
            "operator-out-watch".into(),
            "egress",
            &["liveliness_token"],
            vec![ALL_REPLICAS.into()],
        ),
    ]
}

fn ids(rules: &[Value]) -> Vec<Value> {
    rules.iter().map(|r| r["id"].clone()).collect()
}

/// The access control section: default deny, one subject and one policy
/// per drone and replica, one subject for all operators.
pub fn access_control(fleet: &Fleet) -> Result<Value, RouterConfigError> {
    let mut seen = std::collections::BTreeSet::new();
    for id in fleet
        .uavs
        .iter()
        .chain(&fleet.replicas)
        .chain(&fleet.operators)
    {
        if !seen.insert(id.as_str()) {
            return Err(RouterConfigError::TwoRoles(id.to_string()));
        }
    }
    let (mut rules, mut subjects, mut policies) = (Vec::new(), Vec::new(), Vec::new());
    let mut add = |subject: String, names: Vec<&KeyId>, own: Vec<Value>| {
        subjects.push(json!({ "id": subject, "cert_common_names": names }));
        policies.push(json!({ "id": subject, "rules": ids(&own), "subjects": [subject] }));
        rules.extend(own);
    };
    for uav in &fleet.uavs {
        add(format!("uav-{uav}"), vec![uav], uav_rules(uav));
    }
    for replica in &fleet.replicas {
        add(
            format!("replica-{replica}"),
            vec![replica],
            replica_rules(replica),
        );
    }
    if !fleet.operators.is_empty() {
        add(
            "operators".into(),
            fleet.operators.iter().collect(),
            operator_rules(),
        );
    }
    Ok(json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }))
}

/// The whole router configuration (zenohd `-c FILE`).
pub fn router_config(fleet: &Fleet, setup: &RouterSetup) -> Result<Value, RouterConfigError> {
    if setup.listen.is_empty() {
        return Err(RouterConfigError::NoListen);
    }
    if let Some(plain) = setup.listen.iter().find(|e| !e.starts_with("tls/")) {
        return Err(RouterConfigError::PlainListen(plain.clone()));
    }
    let file = |name: &str| format!("{}/{name}", setup.pki_dir.trim_end_matches('/'));
    Ok(json!({
        "mode": "router",
        "listen": { "endpoints": setup.listen },
        "connect": { "endpoints": [] },
        "scouting": {
            "multicast": { "enabled": false },
            "gossip": { "enabled": false },
        },
        "transport": {
            "link": {
                "tls": {
                    "root_ca_certificate": file(crate::pki::CA_CERT),
                    "listen_certificate": file(&format!("{}.pem", setup.router_name)),
                    "listen_private_key": file(&format!("{}.key", setup.router_name)),
                    "enable_mtls": true,
                    "close_link_on_expiration": true,
                },
            },
        },
        "access_control": access_control(fleet)?,
    }))
}

/// The file text: a header saying how it was made, then the JSON (valid
/// JSON5).
pub fn render(config: &Value, command: &str) -> String {
    let body = serde_json::to_string_pretty(config).unwrap_or_else(|e| format!("{{}} // {e}"));
    format!(
        "// zenohd configuration of a Fly0 fleet: TLS only, mutual TLS, access control\n\
         // by certificate common name, default deny (cloud/src/router_config.rs).\n\
         // Generated; do not edit. Regenerate with:\n\
         //   {command}\n\
         {body}\n"
    )
}

/// The `fly0-cloud router-config` command line that writes this file.
pub fn command_line(fleet: &Fleet, setup: &RouterSetup) -> String {
    let mut command = String::from("fly0-cloud router-config");
    let groups: [(&str, Vec<&str>); 4] = [
        ("--uav", fleet.uavs.iter().map(KeyId::as_str).collect()),
        (
            "--replica",
            fleet.replicas.iter().map(KeyId::as_str).collect(),
        ),
        (
            "--operator",
            fleet.operators.iter().map(KeyId::as_str).collect(),
        ),
        (
            "--listen",
            setup.listen.iter().map(String::as_str).collect(),
        ),
    ];
    for (flag, values) in groups {
        for v in values {
            command.push_str(&format!(" {flag} {v}"));
        }
    }
    command.push_str(&format!(
        " --pki-dir {} --router-name {}",
        setup.pki_dir, setup.router_name
    ));
    command
}

/// The whole file for `fleet` and `setup`, headed by its command line.
pub fn generate(fleet: &Fleet, setup: &RouterSetup) -> Result<String, RouterConfigError> {
    Ok(render(
        &router_config(fleet, setup)?,
        &command_line(fleet, setup),
    ))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn id(s: &str) -> KeyId {
        KeyId::new(s).unwrap()
    }

    fn fleet() -> Fleet {
        Fleet {
            uavs: vec![id("uav-1"), id("uav-2")],
            replicas: vec![id("cloud-a")],
            operators: vec![id("operator")],
        }
    }

    fn setup() -> RouterSetup {
        RouterSetup {
            listen: vec!["tls/0.0.0.0:7447".into()],
            pki_dir: "/etc/zenoh/pki/".into(),
            router_name: "zenohd".into(),
        }
    }

    #[test]
    fn every_identity_has_its_subject_policy_and_only_its_own_keys() {
        let config = router_config(&fleet(), &setup()).unwrap();
        let acl = &config["access_control"];
        assert_eq!(acl["default_permission"], "deny");
        let subjects: Vec<&str> = acl["subjects"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s["id"].as_str().unwrap())
            .collect();
        assert_eq!(
            subjects,
            ["uav-uav-1", "uav-uav-2", "replica-cloud-a", "operators"]
        );
        // Every policy's rules exist, and every rule is in one policy.
        let rules: Vec<&Value> = acl["rules"].as_array().unwrap().iter().collect();
        let in_policies: Vec<&Value> = acl["policies"]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|p| p["rules"].as_array().unwrap())
            .collect();
        assert_eq!(rules.len(), in_policies.len());
        for r in &rules {
            assert!(in_policies.contains(&&r["id"]), "{r}");
        }
        // uav-2's rules never name uav-1's keys.
        let uav2 = rules
            .iter()
            .filter(|r| r["id"].as_str().unwrap().starts_with("uav-uav-2-"));
        for r in uav2 {
            assert!(!r.to_string().contains("uav-1"), "{r}");
        }
        // Only the replica may declare a grounding queryable or a token.
        for r in &rules {
            let text = r["messages"].to_string();
            let id = r["id"].as_str().unwrap();
            if r["flows"][0] == "ingress"
                && (text.contains("liveliness_token")
                    || r["key_exprs"].to_string().contains("grounding")
                        && text.contains("declare_queryable"))
            {
                assert!(id.starts_with("replica-cloud-a-"), "{r}");
            }
        }
        let tls = &config["transport"]["link"]["tls"];
        assert_eq!(tls["listen_certificate"], "/etc/zenoh/pki/zenohd.pem");
        assert_eq!(tls["enable_mtls"], true);
    }

    #[test]
    fn the_deployed_router_file_is_what_the_generator_writes() {
        let fleet = Fleet {
            uavs: vec![id("uav-1"), id("uav-2"), id("uav-3")],
            replicas: vec![id("cloud-a"), id("cloud-b")],
            operators: vec![id("operator")],
        };
        let setup = RouterSetup {
            listen: vec!["tls/0.0.0.0:7447".into()],
            pki_dir: "/etc/zenoh/pki".into(),
            router_name: "zenohd".into(),
        };
        let deployed = include_str!("../../deploy/zenohd.json5");
        assert!(
            deployed == generate(&fleet, &setup).unwrap(),
            "deploy/zenohd.json5 is stale; regenerate it with the command in its header"
        );
    }

    #[test]
    fn plain_listeners_and_double_roles_are_refused() {
        let plain = RouterSetup {
            listen: vec!["tcp/0.0.0.0:7447".into()],
            ..setup()
        };
        assert!(matches!(
            router_config(&fleet(), &plain),
            Err(RouterConfigError::PlainListen(_))
        ));
        let none = RouterSetup {
            listen: vec![],
            ..setup()
        };
        assert_eq!(
            router_config(&fleet(), &none),
            Err(RouterConfigError::NoListen)
        );
        let double = Fleet {
            operators: vec![id("uav-1")],
            ..fleet()
        };
        assert!(matches!(
            router_config(&double, &setup()),
            Err(RouterConfigError::TwoRoles(_))
        ));
    }
}
