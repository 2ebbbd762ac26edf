#!/usr/bin/env python3
"""Render deploy/k8s/kustomization.yaml (resources, namespace, images: the
subset of kustomize it uses) and validate every manifest against the
Kubernetes schema with kubernetes-validate (offline). Exit 1 on any error.

    pip install kubernetes-validate pyyaml && python3 deploy/k8s/validate.py [--print]
"""
import pathlib
import sys

import kubernetes_validate
import yaml

HERE = pathlib.Path(__file__).resolve().parent
K8S_VERSION = "1.30.0"


def render():
    kust = yaml.safe_load((HERE / "kustomization.yaml").read_text())
    unknown = set(kust) - {"apiVersion", "kind", "namespace", "resources", "images"}
    if unknown:
        sys.exit(f"kustomization.yaml: unsupported keys {sorted(unknown)} (extend validate.py)")
    images = {i["name"]: i for i in kust.get("images", [])}
    docs = []
    for res in kust["resources"]:
        for doc in yaml.safe_load_all((HERE / res).read_text()):
            if not doc:
                continue
            if kust.get("namespace") and doc["kind"] != "Namespace":
                doc.setdefault("metadata", {})["namespace"] = kust["namespace"]
            spec = doc.get("spec", {}).get("template", {}).get("spec", {})
            for c in spec.get("containers", []):
                name, _, _ = c["image"].partition(":")
                if name in images:
                    img = images[name]
                    c["image"] = f"{img.get('newName', name)}:{img.get('newTag', 'latest')}"
            docs.append((res, doc))
    return docs


def main():
    docs = render()
    errors = 0
    for res, doc in docs:
        try:
            kubernetes_validate.validate(doc, K8S_VERSION, strict=True)
            print(f"ok   {res}: {doc['kind']} {doc['metadata']['name']}")
        except kubernetes_validate.ValidationError as e:
            errors += 1
            print(f"FAIL {res}: {doc['kind']} {doc['metadata'].get('name')}: {e.message} at {list(e.path)}")
    if "--print" in sys.argv:
        print(yaml.safe_dump_all([d for _, d in docs], sort_keys=False))
    print(f"{len(docs)} manifests, {errors} invalid")
    sys.exit(1 if errors else 0)


if __name__ == "__main__":
    main()
