# The learner pod: discriminator service, learner and the co-located actors, which share
# iceoryx2's /dev/shm and /tmp/iceoryx2 through memory-backed emptyDir volumes. A StatefulSet
# with one replica so the run directory (checkpoints, metrics) lives on a stable volume and a
# restarted pod resumes (learner --resume, service restores its checkpoint directory).
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: pegmarl-learner
  labels: {app.kubernetes.io/name: pegmarl, app.kubernetes.io/component: learner}
spec:
  replicas: 1
  serviceName: pegmarl-learner
  selector:
    matchLabels: {app.kubernetes.io/name: pegmarl, app.kubernetes.io/component: learner}
  template:
    metadata:
      labels: {app.kubernetes.io/name: pegmarl, app.kubernetes.io/component: learner}
    spec:
      securityContext: {runAsUser: 10001, runAsGroup: 10001, fsGroup: 10001, runAsNonRoot: true}
      terminationGracePeriodSeconds: 60
      containers:
        - name: discriminator
          image: pegmarl:dev
          # Loopback only: the learner is in the same pod. BFS-expert demos for the gridworld
          # scenario; mount a demonstration directory and use --demos DIR for your own.
          args: [discriminator, --config, /etc/pegmarl/run.toml, --bfs-demos, lava-2,
                 --checkpoint-dir, /var/lib/pegmarl/run/checkpoints/discriminator]
          volumeMounts:
            - {name: config, mountPath: /etc/pegmarl, readOnly: true}
            - {name: run, mountPath: /var/lib/pegmarl/run}
          resources:
            requests: {cpu: 500m, memory: 256Mi}
        - name: learner
          image: pegmarl:dev
          args: [learner, --config, /etc/pegmarl/run.toml, --run-dir, /var/lib/pegmarl/run,
                 --discriminator, "http://127.0.0.1:50051", --resume]
          ports:
            - {name: ingest, containerPort: 50052}
          volumeMounts: &shared
            - {name: config, mountPath: /etc/pegmarl, readOnly: true}
            - {name: run, mountPath: /var/lib/pegmarl/run}
            - {name: shm, mountPath: /dev/shm}
            - {name: iceoryx2, mountPath: /tmp/iceoryx2}
          resources:
            requests: {cpu: "1", memory: 512Mi}
        - name: actor-0
          image: pegmarl:dev
          args: [actor, --config, /etc/pegmarl/run.toml, --actor-id, "0"]
          volumeMounts: *shared
          resources:
            requests: {cpu: "1", memory: 256Mi}
        - name: actor-1
          image: pegmarl:dev
          args: [actor, --config, /etc/pegmarl/run.toml, --actor-id, "1"]
          volumeMounts: *shared
          resources:
            requests: {cpu: "1", memory: 256Mi}
      volumes:
        - name: config
          configMap: {name: pegmarl-config}
        # iceoryx2 segments: sized for learner_queue_chunks x the largest chunk of every actor.
        - name: shm
          emptyDir: {medium: Memory, sizeLimit: 1Gi}
        - name: iceoryx2
          emptyDir: {medium: Memory, sizeLimit: 64Mi}
  volumeClaimTemplates:
    - metadata: {name: run}
      spec:
        accessModes: [ReadWriteOnce]
        resources:
          requests: {storage: 1Gi}
---
# The learner's gRPC ingest for actors outside its pod.
apiVersion: v1
kind: Service
metadata:
  name: pegmarl-learner
  labels: {app.kubernetes.io/name: pegmarl, app.kubernetes.io/component: learner}
spec:
  selector: {app.kubernetes.io/name: pegmarl, app.kubernetes.io/component: learner}
  ports:
    - {name: ingest, port: 50052, targetPort: ingest}
