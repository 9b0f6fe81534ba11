# The map shards of deploy/slurm/ as a Kubernetes Indexed Job: completion index i builds shard
# i/N of the map (`koala map --shard i/N`), one part file per mapping dataset, into a shared
# volume; `koala map merge` then joins them (the merge Job below, run after this one completes).
#
# NOT TESTED: this project's CI has no Kubernetes cluster. The same shard command is what CI
# runs on Slurm (deploy/slurm/ci-check.sh). Before use, set:
#   - image: an image with the `koala` binary on PATH (built from this repository);
#   - the PersistentVolumeClaim `koala-data`: ReadWriteMany, holding the datasets that
#     `koala synth --scenario SCENARIO --out /data/datasets` wrote;
#   - completions and parallelism: the number of shards N, and KOALA_SHARDS to the same N;
#   - SCENARIO and METHOD.
# Run:
#   kubectl apply -f deploy/kubernetes/map-shards.yaml
#   kubectl wait --for=condition=complete job/koala-map-shards --timeout=24h
#   kubectl apply -f deploy/kubernetes/map-merge.yaml
# A failed index is retried alone (backoffLimitPerIndex) and keeps the parts it finished.
apiVersion: batch/v1
kind: Job
metadata:
  name: koala-map-shards
spec:
  completionMode: Indexed
  completions: 4
  parallelism: 4
  backoffLimitPerIndex: 2
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: map-shard
          image: koala:latest
          env:
            - name: KOALA_SHARDS
              value: "4"
            - name: SCENARIO
              value: paper-36m2
            - name: METHOD
              value: seg-sim-3
          command: ["/bin/bash", "-c"]
          args:
            - |
              set -euo pipefail
              mapfile -t datasets < <(koala scenario runs "$SCENARIO" --kind mapping --data /data/datasets)
              koala map --method "$METHOD" --shard "$JOB_COMPLETION_INDEX/$KOALA_SHARDS" \
                --out /data/parts --dataset "${datasets[@]}"
          resources:
            requests:
              cpu: "2"
              memory: 4Gi
          volumeMounts:
            - name: data
              mountPath: /data
      volumes:
        - name: data
          persistentVolumeClaim:
            claimName: koala-data
