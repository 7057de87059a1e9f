# Generate a liquids dataset with two Kubernetes Indexed Jobs sharing a volume: the
# simulations, then (after the first completes) the renders. Each pod takes the shard
# JOB_COMPLETION_INDEX of LIQUIDS_SHARDS (set it to the job's `completions`; Kubernetes does
# not export the count). Pods that fail are retried; finished work is skipped, partial work
# redone. Apply the first job, wait (`kubectl wait --for=condition=complete job/liquids-sims
# --timeout=24h`), then apply the second. Afterwards:
# `kubectl run --rm -it verify --image=... -- liquids dataset verify /data/paper`.
apiVersion: batch/v1
kind: Job
metadata:
  name: liquids-sims
spec:
  completionMode: Indexed
  completions: 81
  parallelism: 81
  backoffLimitPerIndex: 3
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: generate
          image: registry.example.org/liquids:latest   # an image with the liquids binary
          command: ["liquids", "--quiet", "generate", "--preset", "paper", "--phase", "sims", "--out", "/data/paper"]
          env:
            - name: LIQUIDS_SHARDS
              value: "81"
          resources:
            requests: {cpu: "2", memory: 4Gi}
          volumeMounts:
            - {name: data, mountPath: /data}
      volumes:
        - name: data
          persistentVolumeClaim: {claimName: liquids-data}   # ReadWriteMany
---
apiVersion: batch/v1
kind: Job
metadata:
  name: liquids-renders
spec:
  completionMode: Indexed
  completions: 100
  parallelism: 100
  backoffLimitPerIndex: 3
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: generate
          image: registry.example.org/liquids:latest
          command: ["liquids", "--quiet", "generate", "--preset", "paper", "--phase", "renders", "--out", "/data/paper"]
          env:
            - name: LIQUIDS_SHARDS
              value: "100"
          resources:
            requests: {cpu: "2", memory: 4Gi}
          volumeMounts:
            - {name: data, mountPath: /data}
      volumes:
        - name: data
          persistentVolumeClaim: {claimName: liquids-data}
