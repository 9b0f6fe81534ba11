# Joins the parts of deploy/kubernetes/map-shards.yaml into /data/map.koalamap: the bytes of an
# unsharded `koala map`. NOT TESTED (no Kubernetes in this project's CI); see map-shards.yaml.
apiVersion: batch/v1
kind: Job
metadata:
  name: koala-map-merge
spec:
  backoffLimit: 2
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: merge
          image: koala:latest
          command: ["koala", "map", "merge", "--parts", "/data/parts", "--out", "/data/map.koalamap"]
          resources:
            requests:
              cpu: "1"
              memory: 8Gi
          volumeMounts:
            - name: data
              mountPath: /data
      volumes:
        - name: data
          persistentVolumeClaim:
            claimName: koala-data
