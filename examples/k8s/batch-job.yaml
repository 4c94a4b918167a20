# vti batch as a Kubernetes indexed job: 16 pods, each describing its share of the videos
# (--shard auto reads the pod's JOB_COMPLETION_INDEX; --shards must equal `completions`, which
# Kubernetes does not tell its pods). All pods write to one shared volume; a pod that is
# restarted, or a job run again, skips the videos already stored.
#
#   kubectl apply -f examples/k8s/batch-job.yaml
#   kubectl wait --for=condition=complete job/vti-batch --timeout=24h
#
# The image needs vti on its PATH (`cargo install --path .` after `bash scripts/setup.sh`), and
# the claims name volumes holding the videos and the output folder.
apiVersion: batch/v1
kind: Job
metadata:
  name: vti-batch
spec:
  completionMode: Indexed
  completions: 16
  parallelism: 16
  backoffLimitPerIndex: 2
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: vti
          image: registry.example.org/vti:latest
          command: ["vti", "--threads", "4", "batch", "/data/videos",
                    "--out", "/data/runs/tours", "--shard", "auto", "--shards", "16"]
          resources:
            requests: {cpu: "4", memory: 8Gi}
          volumeMounts:
            - {name: data, mountPath: /data}
      volumes:
        - name: data
          persistentVolumeClaim: {claimName: vti-data}
