# Actors on any node, streaming chunks to the learner over gRPC and receiving weights the same
# way. The replica count is the number of remote actors. A StatefulSet rather than a Deployment
# because every actor needs a unique, stable id: the pod ordinal, offset past the co-located
# actors' ids (ACTOR_ID_OFFSET); `actors.count` in run.toml must cover offset + replicas.
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: pegmarl-actor
  labels: {app.kubernetes.io/name: pegmarl, app.kubernetes.io/component: actor}
spec:
  replicas: 2
  serviceName: pegmarl-actor
  podManagementPolicy: Parallel
  selector:
    matchLabels: {app.kubernetes.io/name: pegmarl, app.kubernetes.io/component: actor}
  template:
    metadata:
      labels: {app.kubernetes.io/name: pegmarl, app.kubernetes.io/component: actor}
    spec:
      securityContext: {runAsUser: 10001, runAsGroup: 10001, runAsNonRoot: true}
      terminationGracePeriodSeconds: 15
      containers:
        - name: actor
          image: pegmarl:dev
          env:
            - {name: ACTOR_ID_OFFSET, value: "2"}
            - name: POD_NAME
              valueFrom: {fieldRef: {fieldPath: metadata.name}}
          command: [/bin/sh, -c]
          args:
            - exec /usr/local/bin/pegmarl actor --config /etc/pegmarl/run.toml
              --actor-id "$$(( ${POD_NAME##*-} + ACTOR_ID_OFFSET ))"
              --learner-grpc http://pegmarl-learner:50052
          volumeMounts:
            - {name: config, mountPath: /etc/pegmarl, readOnly: true}
          resources:
            requests: {cpu: "1", memory: 256Mi}
      volumes:
        - name: config
          configMap: {name: pegmarl-config}
